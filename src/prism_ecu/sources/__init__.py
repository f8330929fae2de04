"""Inputs: bytes or simulations in, time-stamped IMU and RTS samples out."""
