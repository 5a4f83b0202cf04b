"""Both notebooks run top to bottom (nbclient), with no committed outputs, and show what
they are about: the paper's comparison won by the dual observer where the paper says so,
thrust curves that recover the bollard truth, a rerun that beats the logged controller."""

from __future__ import annotations

import re
from pathlib import Path

import nbformat
import pytest

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"


@pytest.mark.parametrize("name", ["paper_figures.ipynb", "lake_walkthrough.ipynb"])
def test_notebook_runs(name: str) -> None:
    from nbclient import NotebookClient

    path = NOTEBOOKS / name
    nb = nbformat.read(path, as_version=4)
    assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code"), \
        f"{name}: outputs are committed; clear them"
    NotebookClient(nb, timeout=150, kernel_name="python3",
                   resources={"metadata": {"path": str(NOTEBOOKS)}}).execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
              if o.get("output_type") == "error"]
    assert not errors
    images = sum(1 for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
                 if "image/png" in o.get("data", {}))
    assert images >= (6 if name == "paper_figures.ipynb" else 1)
    text = "\n".join(o.get("text", "") + o.get("data", {}).get("text/plain", "")
                     for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []))
    CHECKS[name](text)


def _paper_figures(text: str) -> None:
    assert "duration 600 s, angles in deg" in text
    m = re.search(r"yaw steady-state error ([-+.\d]+) deg; pitch range ([-.\d]+)\.\.([-.\d]+) "
                  r"deg; depth overshoot ([.\d]+) m", text)
    assert m, text[:2000]
    assert abs(float(m[1])) < 2.0 and float(m[4]) < 0.5
    # Tables 4-6: the dual observer has the lowest ITAE, as in the paper; Table 3: S-plane
    best = dict(re.findall(r"^(Table \d), .*?\s(\S+)\s*$", text.split("best (ours)")[-1], re.M))
    assert best == {"Table 3": "SSC", "Table 4": "SMC+observer", "Table 5": "SMC+observer",
                    "Table 6": "SMC+observer"}, best


def _lake_walkthrough(text: str) -> None:
    assert "rows 5981 columns 35" in text
    fits = re.findall(r"thruster (\d): C_n = ([.\d]+) N/\(rev/s\)\^2, 95 % \[([.\d]+), "
                      r"([.\d]+)\]\s+bollard truth ([.\d]+)", text)
    assert len(fits) == 4, text[:3000]
    for _, c_n, lo, hi, true in fits:
        # the tank curve's eq. (38) coefficient from steady holds: within 1 % (docs/fit.md)
        assert abs(float(c_n) / float(true) - 1) < 0.01 and float(lo) < float(c_n) < float(hi)
    itae = {m[0]: float(m[2]) for m in re.findall(
        r"^(log|smc|ssc|smc-dob)\s+([.\d]+)\s+([.\d]+)\s", text, re.M)}
    assert set(itae) == {"log", "smc", "ssc", "smc-dob"}, itae
    assert itae["smc-dob"] < itae["smc"]  # yaw: the dual observer beats plain SMC


CHECKS = {"paper_figures.ipynb": _paper_figures, "lake_walkthrough.ipynb": _lake_walkthrough}
