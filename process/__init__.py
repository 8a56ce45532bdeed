"""wirescan process: segmentation, SfM and the wire-plane minimisation (after the flight)."""
