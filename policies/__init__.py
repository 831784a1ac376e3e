"""Scooping policies and the geometric representation they act on."""
