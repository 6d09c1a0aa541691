"""Depth estimated from a light field's own views (``--depth estimate``): a stage of its own,
used by capture (``lfplay pack`` of folders without depth) and by the importers."""
