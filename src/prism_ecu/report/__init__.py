"""Accuracy statistics and figures comparing processed POIs with ground truth."""
