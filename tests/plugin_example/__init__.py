"""An example external method package (see README, "Add a new method")."""
