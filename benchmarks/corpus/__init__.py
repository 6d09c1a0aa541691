"""The Blender test corpus of issue 11: scenes built with bpy, captured and packed (see corpus.py)."""
