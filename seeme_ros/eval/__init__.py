"""Offline evaluation: inputs, bags, the stream-driven runner and the report."""
