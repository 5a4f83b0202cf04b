"""Batches and campaigns on Dask LocalClusters: 2 single-threaded worker processes where the
test needs process isolation (the sample logs, a killed worker, the CLI), 2 worker threads of
this process elsewhere (the compiled kernels then load once)."""

from __future__ import annotations

import os
import re
import shutil
import signal
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from auvlog.fleet.batch import run_batch
from auvlog.fleet.catalog import Catalog
from auvlog.table import read_table
from auvlog_cli.app import app

REPO = Path(__file__).resolve().parents[1]
SAMPLES = REPO / "sample_logs"


@pytest.fixture(scope="module")
def cluster(tmp_path_factory: pytest.TempPathFactory):
    """Two worker processes. The kernels their tasks run are compiled here first (a short
    log ingested and replayed with the smoother, as `auvlog.fleet.tasks` does), so that each
    worker, and the one restarted after a kill, loads them from numba's cache instead of
    compiling them again (on a cold machine, minutes of the suite)."""
    from distributed import LocalCluster

    from auvlog.ingest import ingest_to_parquet
    from auvlog.replay import replay
    from auvlog.vehicle import load_vehicle

    folder = tmp_path_factory.mktemp("warm")
    ingest_to_parquet(_short_log(folder, "warm", 300), folder / "warm.parquet",
                      mapping=folder / "warm.map.toml")
    replay(read_table(folder / "warm.parquet")[0], load_vehicle(), smoother=True)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=":0") as c:
        yield c


@pytest.fixture(scope="module")
def threads():
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                      dashboard_address=":0") as c:
        yield c


def _short_log(folder: Path, name: str, rows: int) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    lines = (SAMPLES / "field-test-1.csv").read_text().splitlines(keepends=True)
    log = folder / f"{name}.csv"
    log.write_text("".join(lines[: rows + 1]))
    shutil.copy(SAMPLES / "field-test-1.map.toml", folder / f"{name}.map.toml")
    return log


def _no_temporaries(root: Path) -> bool:
    return not list(root.rglob("*.tmp"))


def test_batch_ingest_over_sample_logs_with_a_corrupt_log(tmp_path, cluster):
    logs = tmp_path / "logs"
    shutil.copytree(SAMPLES, logs)
    (logs / "broken.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\x00garbage" * 50)
    done = []
    with Catalog(tmp_path / "c.duckdb") as cat:
        cat.add([logs])
        res = run_batch(cat, "ingest", scheduler=cluster.scheduler_address,
                        progress=lambda d, n, name, st: done.append((d, n, name, st)))
        m = cat.missions().set_index("name")
        assert res.ok == 3 and res.failed == 1  # broken.mcap (the tank test ingests with its map)
        assert [d for d, *_ in done] == [1, 2, 3, 4] and {n for _, n, *_ in done} == {4}
        assert m.loc["field-test-1", "ingest"] == "ok" and m.loc["field-test-2", "ingest"] == "ok"
        assert m.loc["field-test-1", "duration_s"] == pytest.approx(600.0, abs=0.2)
        assert m.loc["field-test-1", "distance_m"] == pytest.approx(600.0, rel=0.02)
        assert m.loc["field-test-2", "start_utc"] == pd.Timestamp("2021-06-14 11:05:00")
        assert m.loc["broken", "ingest"] == "failed" and m.loc["tank-test", "ingest"] == "ok"
        errors = dict(res.failures)
        assert "broken.mcap" in errors["broken"] and "\n" not in errors["broken"]
        for r in cat.results("ingest").itertuples():
            if r.status == "ok":
                frame, meta = read_table(cat.result_path(r.path))
                assert meta["source_sha256"] == r.sha256 and len(frame) >= 520  # tank: 520 rows
        # a finished batch again does no work (no cluster is even contacted)
        again = run_batch(cat, "ingest", scheduler="tcp://127.0.0.1:9")
        assert (again.ok, again.failed, again.skipped, again.workers) == (0, 0, 4, 0)
        # the next stage: a mission that never ingested fails at once with that reason
        rep = run_batch(cat, "replay", where="name = 'broken'", scheduler="tcp://127.0.0.1:9")
        assert rep.failed == 1 and rep.failures[0][1].startswith("not ingested: ")
    assert _no_temporaries(tmp_path)


def test_batch_fit_records_intervals(tmp_path, threads):
    _short_log(tmp_path / "logs", "dive", 600)
    with Catalog(tmp_path / "c.duckdb") as cat:
        cat.add([tmp_path / "logs"])
        res = run_batch(cat, "fit", scheduler=threads.scheduler_address)
        assert (res.ok, res.failed) == (1, 0), res.failures
        est = cat.estimates("AUV-R")
        cn = est[est["quantity"] == "C_n"]
        assert sorted(cn["thruster"]) == [1, 2, 3, 4]
        assert ((cn["ci_lo"] <= cn["value"]) & (cn["value"] <= cn["ci_hi"])).all()
        table = pd.read_parquet(cat.result_path(cat.results("fit")["path"].iloc[0]))
        assert {"K_1", "tau", "C_n"} <= set(table["quantity"])


def test_batch_report(tmp_path, threads):
    _short_log(tmp_path / "logs", "dive", 300)
    with Catalog(tmp_path / "c.duckdb") as cat:
        cat.add([tmp_path / "logs"])
        res = run_batch(cat, "report", scheduler=threads.scheduler_address)
        assert (res.ok, res.failed) == (1, 0), res.failures
        html = cat.result_path(cat.results("report")["path"].iloc[0]).read_text()
        assert html.lstrip().lower().startswith("<!doctype html")
        # self-contained outside the inline scripts (BokehJS holds URL strings it never
        # loads; tests/test_report_render.py watches the page's requests)
        page = re.sub(r"<script[^>]*>.*?</script>", "", html, flags=re.DOTALL | re.IGNORECASE)
        assert "<script src" not in html.lower()
        assert "http://" not in page and "https://" not in page


def test_cli_batch(tmp_path, cluster):
    runner = CliRunner()
    _short_log(tmp_path / "logs", "dive", 300)
    cat = str(tmp_path / "c.duckdb")
    assert runner.invoke(app, ["catalog", "add", str(tmp_path / "logs"), "--catalog", cat]) \
        .exit_code == 0
    res = runner.invoke(app, ["batch", "ingest", "--catalog", cat, "--workers", "0"])
    assert res.exit_code == 2 and res.output.startswith("error: --workers: must be >= 1")
    res = runner.invoke(app, ["batch", "ingest", "--catalog", cat,
                              "--scheduler", cluster.scheduler_address])
    assert res.exit_code == 0, res.output
    assert "ingest: 1 ok, 0 failed" in res.output and "2 workers" in res.output
    res = runner.invoke(app, ["batch", "ingest", "--catalog", cat, "--json"])
    assert res.exit_code == 0 and '"skipped": 1' in res.output
    res = runner.invoke(app, ["batch", "ingest", "--catalog", cat, "--where", "x;"])
    assert res.exit_code == 2 and res.output.startswith("error: --where")
    # a mission that fails: the others are done, the exit code says so (1), no stray lines
    (tmp_path / "logs" / "bad.csv").write_text("t[s],u[m/s]\n")
    assert runner.invoke(app, ["catalog", "add", str(tmp_path / "logs"), "--catalog", cat]) \
        .exit_code == 0
    res = runner.invoke(app, ["batch", "ingest", "--catalog", cat,
                              "--scheduler", cluster.scheduler_address])
    assert res.exit_code == 1, res.output
    assert res.output.splitlines()[0].startswith("failed bad: ")
    assert "ingest: 0 ok, 1 failed, 1 already done" in res.output


# ---------------------------------------------------------------------------- campaigns
def test_campaign_records_resumes_and_reproduces_draws(tmp_path, threads):
    from auvlog.fleet.campaign import run_campaign
    from auvlog.harness import draw
    from auvlog.metrics import itae_table
    from auvlog.sim import simulate
    from auvlog.vehicle import load_vehicle

    with Catalog(tmp_path / "c.duckdb") as cat:
        kw = {"draws": 3, "controllers": ("ssc", "smc"), "draws_per_task": 2,
              "duration_s": 5.0, "seed": 40, "scheduler": threads.scheduler_address}
        res = run_campaign(cat, **kw)
        assert res.tasks_run == 4 and len(res.frame) == 6
        assert sorted(res.frame["seed"].unique()) == [40, 41, 42]
        assert res.frame["error"].isna().all()
        assert pd.read_parquet(res.parquet).shape == res.frame.shape
        page = res.html.read_text()
        assert "data:image/png;base64," in page and "http" not in page.replace("https", "")
        summary = res.summary()
        assert set(summary["controller"]) == {"ssc", "smc"} and len(summary) == 8
        # draw 42 is the harness draw at seed 42, flown with its noise seed
        nominal = load_vehicle()
        run = simulate(str(REPO / "scenarios" / "paper-eq53.toml"), "ssc", vehicle=nominal,
                       plant=draw(42, nominal=nominal).plant, noise=True, seed=42,
                       uncertainty=True, duration_s=5.0)
        direct = itae_table(run.frame)
        row = res.frame[(res.frame["controller"] == "ssc") & (res.frame["seed"] == 42)]
        assert row[["itae_u", "itae_psi", "itae_theta", "itae_z"]].to_numpy()[0] == \
            pytest.approx([direct[a] for a in ("u", "psi", "theta", "z")], rel=1e-9)
        # finished: nothing to run; interrupted (one task's rows lost): only that task reruns
        assert run_campaign(cat, **kw).tasks_run == 0
        cat.con.execute("DELETE FROM campaign_itae WHERE controller = 'smc' AND chunk = 1")
        again = run_campaign(cat, **kw)
        assert again.tasks_run == 1 and len(again.frame) == 6


@pytest.mark.parametrize("text, field", [
    ("C_m = 0.1\n", "C_m"),
    ("tau_s = 3.0\n", "tau_s"),
    ("C_n = -0.1\n", "C_n"),
    ("lam0 = [0.1, 0.0]\n", "lam0"),
])
def test_vary_spec_errors_name_file_and_field(tmp_path, text, field):
    spec = tmp_path / "vary.toml"
    spec.write_text(text)
    res = CliRunner().invoke(app, ["campaign", "--draws", "1", "--vary", str(spec),
                                   "--catalog", str(tmp_path / "c.duckdb")])
    assert res.exit_code == 2
    assert res.output.startswith(f"error: {spec}: {field}:")
    assert len(res.output.strip().splitlines()) == 1
    assert not (tmp_path / "c.duckdb").exists()


def test_vary_spec_is_read():
    from auvlog.fleet.campaign import load_ranges

    spec = REPO / "docs" / "examples" / "campaign-mild.toml"
    r = load_ranges(spec)
    assert (r.C_n, r.K_1, r.tau_s) == (0.05, 0.05, (2.0, 6.0))


def test_killed_worker_loses_no_result(tmp_path, cluster):
    from distributed import Client

    folder = tmp_path / "logs"
    for k in range(4):
        _short_log(folder, f"dive-{k}", 300 + 50 * k)
    killed = []
    with Client(cluster) as client, Catalog(tmp_path / "c.duckdb") as cat:
        cat.add([folder])

        def kill_one(done: int, total: int, name: str, status: str) -> None:
            if killed:
                return
            busy = [w for w, tasks in client.processing().items() if tasks]
            target = busy[0] if busy else next(iter(client.scheduler_info()["workers"]))
            pid = client.run(os.getpid, workers=[target])[target]
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

        res = run_batch(cat, "replay", scheduler=cluster.scheduler_address, progress=kill_one)
        assert killed
        assert (res.ok, res.failed) == (4, 0)
        m = cat.missions()
        assert (m["ingest"] == "ok").all() and (m["replay"] == "ok").all()
        for r in cat.results("replay").itertuples():
            frame, _ = read_table(cat.result_path(r.path))
            assert "loss_smooth_1" in frame
        est = cat.estimates("AUV-R")
        assert set(est["quantity"]) == {"loss_per_thrust"} and len(est) == 4 * 4
        assert (est["ci_lo"] <= est["value"]).all() and (est["value"] <= est["ci_hi"]).all()
        assert run_batch(cat, "replay", scheduler=cluster.scheduler_address).skipped == 4
        client.wait_for_workers(2, timeout=60)  # the nanny restarted the killed one
    assert _no_temporaries(tmp_path)
