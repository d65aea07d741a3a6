"""Helpers the tests own (and the benchmarks that soak what the tests sample)."""
