"""Headless experiments: the paper tables, the rate study, benchmarks."""
