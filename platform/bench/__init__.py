"""Benchmarks: scripts that print numbers, each run side by side with its baseline."""
