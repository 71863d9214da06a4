"""File formats of CONTRACT.md (points, track, subject) and safe writing.  No bpy, no OpenCV."""
