"""The `ndae` command line that chains the other packages."""
