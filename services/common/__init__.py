"""Pieces every service shares: back-end selection, errors."""
