"""The canonical log schema: channel name -> SI unit and description (the glossary).

Every table auvlog reads or writes uses these names. Units are SI (m, s, rad, N, N m,
rev/s, V, A). ``z`` is depth, positive down; ``psi`` is wrapped to (-pi, pi].
Thrusters are numbered as in the paper: 1 left main, 2 right main, 3 front vertical,
4 back vertical. See docs/log-schema.md.
"""

from __future__ import annotations

from dataclasses import dataclass

N_THRUSTERS = 4


@dataclass(frozen=True)
class Channel:
    """One canonical channel."""

    name: str
    unit: str  # pint-compatible SI unit string
    description: str
    kind: str = "continuous"  # "continuous" (interpolated) or "command" (zero-order hold)


def _thruster_channels() -> list[Channel]:
    out: list[Channel] = []
    for i in range(1, N_THRUSTERS + 1):
        out += [
            Channel(f"n_{i}", "rev/s", f"thruster {i} shaft speed, signed"),
            Channel(f"T_pd_{i}", "N", f"thruster {i} commanded thrust", "command"),
            Channel(f"V_{i}", "V", f"thruster {i} motor voltage"),
            Channel(f"I_{i}", "A", f"thruster {i} motor current"),
        ]
    return out


CHANNELS: dict[str, Channel] = {
    c.name: c
    for c in [
        Channel("t", "s", "time since the log start"),
        Channel("u", "m/s", "surge velocity (body)"),
        Channel("v", "m/s", "sway velocity (body)"),
        Channel("w", "m/s", "heave velocity (body)"),
        Channel("p", "rad/s", "roll rate"),
        Channel("q", "rad/s", "pitch rate"),
        Channel("r", "rad/s", "yaw rate"),
        Channel("x", "m", "north position"),
        Channel("y", "m", "east position"),
        Channel("z", "m", "depth, positive down"),
        Channel("phi", "rad", "roll angle"),
        Channel("theta", "rad", "pitch angle"),
        Channel("psi", "rad", "yaw (heading), wrapped to (-pi, pi]"),
        *_thruster_channels(),
        Channel("X", "N", "controller surge force", "command"),
        Channel("Z", "N", "controller heave force", "command"),
        Channel("M", "N*m", "controller pitch moment", "command"),
        Channel("N", "N*m", "controller yaw moment", "command"),
        Channel("u_d", "m/s", "surge speed set-point", "command"),
        Channel("psi_d", "rad", "yaw set-point", "command"),
        Channel("z_d", "m", "depth set-point", "command"),
        Channel("theta_d", "rad", "pitch set-point", "command"),
    ]
}

ANGLE_CHANNELS = ("phi", "theta", "psi", "psi_d", "theta_d")
"""Channels that are angles: their differences are wrapped, never interpolated across +-pi."""


def unit_of(name: str) -> str:
    """SI unit of a canonical channel, or of a derived column named ``<name>[unit]``."""
    if name in CHANNELS:
        return CHANNELS[name].unit
    raise KeyError(name)
