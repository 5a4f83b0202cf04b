"""Fleet scale: a catalogue of missions, batches on Dask, Monte Carlo campaigns, trends."""
