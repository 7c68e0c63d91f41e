"""The process environment of a rig run: DDS discovery on this host, the ROS domain."""

from __future__ import annotations

import os

__all__ = ['domain_id_or_default', 'loopback_environment']


def loopback_environment(env: dict[str, str] | None = None) -> dict[str, str]:
    """``env`` (default: os.environ) with DDS discovery on this host unless the caller set it."""
    out = dict(os.environ if env is None else env)
    out.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if out.get('ROS_DISTRO') == 'humble':  # Jazzy deprecates it and warns at every node start
        out.setdefault('ROS_LOCALHOST_ONLY', '1')
    return out


def domain_id_or_default(domain_id: int | None) -> int:
    """``domain_id``, else ``$ROS_DOMAIN_ID``, else 0 (as rcl chooses it)."""
    if domain_id is not None:
        return domain_id
    return int(os.environ.get('ROS_DOMAIN_ID', '0') or 0)
