"""Foxglove (and Lichtblick): a live session over Foxglove's WebSocket protocol (``manami foxglove``)."""
