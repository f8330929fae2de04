"""File formats of the offline contract (CSV columns, TOML configuration on disk)."""
