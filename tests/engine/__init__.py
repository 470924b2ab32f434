"""An independent time-stepping finger-object contact engine and its self-checks."""
