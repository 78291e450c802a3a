"""Benchmarks of bss (`make bench`); each module has run() -> dict of figures measured in its own process."""
