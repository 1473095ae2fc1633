"""Built-in benchmark suites (``*.toml``) and speed benchmarks (``speed.py``)."""
