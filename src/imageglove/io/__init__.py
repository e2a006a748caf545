"""Sources and sinks: frame sources, the pose stream, video output."""
