"""Vehicle files: loading, validation errors naming file and key, round trip."""

from __future__ import annotations

import dataclasses
import tomllib

import pytest

from auvlog.errors import VehicleFileError
from auvlog.vehicle import default_vehicle_path, load_vehicle, vehicle_to_toml, write_vehicle


def _mutated(tmp_path, old: str, new: str):
    text = default_vehicle_path().read_text()
    assert old in text
    p = tmp_path / "v.toml"
    p.write_text(text.replace(old, new, 1))
    return p


def test_bundled_vehicle_has_paper_values(vehicle):
    assert vehicle.rigid_body.mass_kg == 44.1
    assert vehicle.hydrodynamics.N_ur == -27.2
    assert vehicle.thrusters.tau == (4.0, 3.0, 3.0, 3.0)


@pytest.mark.parametrize(
    ("old", "new", "key", "what"),
    [
        ("mass_kg = 44.1", "mass_kg = -44.1", "rigid_body.mass_kg", "> 0"),
        ("mass_kg = 44.1", "mass_kg = nan", "rigid_body.mass_kg", "finite"),
        ("mass_kg = 44.1", 'mass_kg = "heavy"', "rigid_body.mass_kg", "number"),
        ("mass_kg = 44.1\n", "", "rigid_body.mass_kg", "missing"),
        ("X_uu = -6.44", "X_uuu = -6.44", "hydrodynamics.X_uuu", "unknown"),
        ("C_n = [0.87, 0.87, 0.87, 0.87]", "C_n = [0.87, 0.87]", "thrusters.C_n", "list of 4"),
        ('motor_law = "speed-loop"', 'motor_law = "magic"', "thrusters.motor_law", "one of"),
    ],
)
def test_bad_vehicle_file_is_one_line_error(tmp_path, old, new, key, what):
    p = _mutated(tmp_path, old, new)
    with pytest.raises(VehicleFileError) as err:
        load_vehicle(p)
    msg = str(err.value)
    assert "\n" not in msg
    assert str(p) in msg and key in msg and what in msg


def test_not_toml(tmp_path):
    p = tmp_path / "v.toml"
    p.write_text("this is [not toml")
    with pytest.raises(VehicleFileError, match="not valid TOML"):
        load_vehicle(p)


def test_round_trip(tmp_path, vehicle):
    changed = vehicle.with_values(thrusters={"K_1": (0.031, 0.032, 0.033, 0.034)},
                                  provenance={"sha256": "abc", "date": "2026-12-14"})
    p = write_vehicle(changed, tmp_path / "fitted.toml")
    back = load_vehicle(p)
    assert back == dataclasses.replace(changed, source=str(p))
    assert tomllib.loads(vehicle_to_toml(changed))["provenance"]["sha256"] == "abc"


def test_rewrite_keeps_the_comments_of_the_source_file(tmp_path, vehicle):
    source = default_vehicle_path().read_text()
    changed = vehicle.with_values(thrusters={"C_n": (0.91, 0.88, 0.87, 0.85)})
    text = write_vehicle(changed, tmp_path / "fitted.toml").read_text()
    comments = [line.split("#", 1)[1] for line in source.splitlines() if "#" in line]
    assert all(c in text for c in comments), "a comment of the source file was dropped"
    (line,) = [ln for ln in text.splitlines() if ln.startswith("C_n")]
    assert "0.91" in line and "# N/(rev/s)^2, F = C_n n|n| (eq. 38)" in line
    # unchanged values keep their spelling ("8.0980", not "8.098")
    assert "I_y_kgm2 = 8.0980" in text
    assert load_vehicle(tmp_path / "fitted.toml").thrusters.C_n == (0.91, 0.88, 0.87, 0.85)


def test_rewrite_without_a_source_file_writes_plain_toml(tmp_path, vehicle):
    built = dataclasses.replace(vehicle, source="")
    text = write_vehicle(built, tmp_path / "v.toml").read_text()
    assert "#" not in text and load_vehicle(tmp_path / "v.toml") == dataclasses.replace(
        built, source=str(tmp_path / "v.toml"))


def test_provenance_paths_are_relative_to_the_written_file(tmp_path, vehicle):
    log = tmp_path / "logs" / "dive.csv"
    log.parent.mkdir()
    log.write_text("t\n0\n")
    changed = vehicle.with_values(provenance={"thrust_curve": {"tool": "x", "sources": [str(log)]}})
    out = tmp_path / "vehicles" / "fitted.toml"
    out.parent.mkdir()
    write_vehicle(changed, out)
    assert load_vehicle(out).provenance["thrust_curve"]["sources"] == ["../logs/dive.csv"]
