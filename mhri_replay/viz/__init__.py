"""Rerun visualisation."""
