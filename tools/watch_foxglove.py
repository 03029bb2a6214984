"""Placeholder; filled in below."""

from __future__ import annotations


def foxglove() -> None:
    """Stream the swarm live to Foxglove."""
