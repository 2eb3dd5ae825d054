"""The harness floor: the public API, references, runner, metrics, tables, figures and CLI.

Imports ``dispbench.methods`` and ``dispbench.datasets``; nothing imports it but the facade.
"""
