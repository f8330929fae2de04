"""The terminal tool's logic (monitor, scan, configuration client), apart from argument parsing."""
