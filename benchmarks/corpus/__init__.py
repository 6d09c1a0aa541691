"""The Blender test corpus: scenes built with bpy, captured and packed (see corpus.py)."""
