"""imageglove: one webcam, a coloured-cap glove and a printed palm marker make a data glove."""

from __future__ import annotations

__version__ = "0.1.0"
