"""Data gloves onto finger joints under each wrist (filled in below)."""

from __future__ import annotations


def add_gloves(motion, take, rig, cal):
    return motion, {}
