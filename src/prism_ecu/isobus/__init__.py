"""ISO 11783 / J1939 / NMEA 2000 network layer: identifiers, NAME, address claim, transport.

Sans-I/O state machines: they take received frames and the current time (``now_s``, from the
runtime's one clock) and return frames to send. They know nothing of positions or of python-can.
"""
