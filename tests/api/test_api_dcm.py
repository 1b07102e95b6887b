"""GET /controllers/{id}.dcm: an ASAM DCM 2.0 file that parses back to the stored matrices."""

from __future__ import annotations

import re
from typing import Any

import numpy as np
from numpy.testing import assert_array_equal


def _spd(rng: np.random.Generator, n: int) -> np.ndarray:
    a = rng.normal(size=(n, n))
    return np.asarray(a @ a.T + n * np.eye(n))


def parse_dcm(text: str) -> dict[str, dict[str, Any]]:
    """A small DCM reader: FESTWERTEBLOCK name nx [@ ny] ... WERT rows ... END."""
    blocks: dict[str, dict[str, Any]] = {}
    lines = [ln.strip() for ln in text.splitlines()]
    assert "KONSERVIERUNG_FORMAT 2.0" in lines
    i = 0
    while i < len(lines):
        head = re.fullmatch(r"FESTWERTEBLOCK (\S+) (\d+)(?: @ (\d+))?", lines[i])
        i += 1
        if head is None:
            continue
        name, nx, ny = head.group(1), int(head.group(2)), int(head.group(3) or 1)
        block: dict[str, Any] = {"rows": []}
        while lines[i] != "END":
            key, _, rest = lines[i].partition(" ")
            if key == "WERT":
                block["rows"].append([float(v) for v in rest.split()])
            else:
                block[key] = rest.strip().strip('"')
            i += 1
        values = np.array(block["rows"])
        assert values.shape == (ny, nx), (name, values.shape)
        block["values"] = values
        blocks[name] = block
    return blocks


def test_dcm_parses_back_to_the_same_matrices(api: Any) -> None:
    rng = np.random.default_rng(5)
    regions = [
        {
            "region": r,
            "theta": [1000.0 + 150 * r, 10.0 + 2.5 * r],
            "P": _spd(rng, 4).tolist(),
            "Q": _spd(rng, 4).tolist(),
            "R": _spd(rng, 3).tolist(),
            "score_default": None,
            "score_tuned": None,
        }
        for r in (0, 7, 11)
    ]
    record = api.store.controller_sets.add(
        regions=regions, provenance={"plant": "airpath4", "preset": "paper"}, responses=None
    )
    got = api.client.get(f"/api/v1/controllers/{record.id}.dcm", headers=api.auth("calibrator"))
    assert got.status_code == 200
    assert got.headers["content-type"].startswith("text/plain")
    assert f'controller_{record.id}.dcm"' in got.headers["content-disposition"]
    blocks = parse_dcm(got.text)
    assert len(blocks) == 4 * len(regions)
    for entry in regions:
        r = entry["region"]
        for m in ("P", "Q", "R"):
            block = blocks[f"MPCTUNE_{m}_R{r:02d}"]
            assert_array_equal(block["values"], np.array(entry[m]))  # exact (17 digits)
            assert block["EINHEIT_W"] == "-"
            assert block["FUNKTION"] == "MPCTUNE"
        assert "p_im p_em W_c F_egr" in blocks[f"MPCTUNE_Q_R{r:02d}"]["LANGNAME"]
        assert "u_thr u_egr u_vgt" in blocks[f"MPCTUNE_R_R{r:02d}"]["LANGNAME"]
        assert_array_equal(blocks[f"MPCTUNE_THETA_R{r:02d}"]["values"], [entry["theta"]])
    assert (
        api.client.get("/api/v1/controllers/999999.dcm", headers=api.auth("calibrator")).status_code
        == 404
    )
    assert api.client.get(f"/api/v1/controllers/{record.id}.dcm").status_code == 401
