"""Kinect tracker (thesis sec. 4.2.2, 6.5.2): background, detector, filter, calibration."""
