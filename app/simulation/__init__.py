"""The one lot simulator: the demo, the tests and the benchmarks make their lots with it."""
