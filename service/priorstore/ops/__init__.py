"""Running a store: the `priorstore` command, backup and restore, verify, export and import."""
