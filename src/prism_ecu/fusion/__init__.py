"""Pure fusion maths: frames, rotations, RTS polar geometry, Helmert, attitude estimators, POI.

Nothing in this package does I/O or reads a clock; every sample carries its own timestamp (s).
Frames are defined in docs/frames.md.
"""
