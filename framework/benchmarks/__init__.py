"""Simulated benchmarks the framework generates data on and evaluates policies in."""
