"""prism-ecu: Smart Prism fusion core and virtual-GNSS ECU."""

__version__ = "0.1.0"
