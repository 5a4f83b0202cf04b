"""The auvlog command line (import name ``auvlog_cli``): parse, call the library, print."""
