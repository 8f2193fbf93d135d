"""The `dnbv` command line."""
