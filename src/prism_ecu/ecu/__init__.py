"""The ECU runtime: one event loop wiring sources → fusion → PGNs → bus, with status."""
