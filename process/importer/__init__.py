"""Photos and autopilot logs recorded by others, turned into a wirescan flight log.

``wirescan import`` (and ``wirescan process DIR_OF_PHOTOS``) read:

- EXIF (Pillow): capture time, GPS position and its accuracy, focal length,
  focal-plane resolution, 35 mm equivalent, make/model, size, orientation;
- DJI's XMP packet (defusedxml): gimbal and aircraft attitude, altitudes, RTK
  state and standard deviations, the factory calibration;
- autopilot logs: tlogs and DataFlash ``.bin`` (pymavlink), ULog (pyulog);

and write the flight log through :class:`capture.flightlog.FlightLogWriter`.
"""
