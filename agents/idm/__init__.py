"""Inverse dynamics: slots of two frames -> the action between them."""
