"""wirescan capture: runs on the companion computer; the flight-log library lives here."""
