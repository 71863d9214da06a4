"""Blender extension entry point of Hand Capture (blender_manifest.toml beside this file).

Blender imports this folder as ``bl_ext.<repo>.handcapture``; everything lives in the ``handcapture``
package below it, reached by relative imports only.  The CLI (``import handcapture``) never imports
this file.
"""

from .handcapture.blender.addon import register, unregister

__all__ = ["register", "unregister"]
