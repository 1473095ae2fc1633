"""The MJCF models shipped with flexbench (package data; see docs/models.md)."""
