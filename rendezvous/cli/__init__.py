"""The `rendezvous` command line: one module per verb group, above everything else."""
