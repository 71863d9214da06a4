"""Vision: cameras, calibration, boards (OpenCV + numpy; no bpy).

``camera`` holds `Camera` / `CameraGroup` (projection, triangulation, calibration files),
``calibrate`` estimates them from board images and ``board`` renders printable boards.
"""
