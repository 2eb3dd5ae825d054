"""An example external method package (see docs/new-method.md)."""
