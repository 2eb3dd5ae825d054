"""Standalone tools: reproductions and one-off measurements."""
