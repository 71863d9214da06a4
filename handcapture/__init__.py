"""handcapture: hand motion capture from colour-marked gloves after Lee & Kunii 1995.

The core (``hand``, ``fit``, ``io``) needs numpy only; ``vision`` adds OpenCV; ``blender`` adds bpy.
"""

__version__ = "0.1.0"
