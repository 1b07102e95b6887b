"""Argument checks of the plant: clear errors, no silent NaN; light imports."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from mpctune.errors import InvalidInputError, OutOfEnvelopeError
from mpctune.plant import AirPath4, feedforward, linearise, steady_state, u_nominal
from mpctune.plant.parameters import N_PARAMS, VECTOR_NAMES, load_parameters, params_vector

PLANT = AirPath4()
X = np.array([146e3, 150e3, 0.23, 0.067])


@pytest.mark.parametrize(
    ("theta", "quantity"),
    [((2500, 100), "n_e"), ((400, 100), "n_e"), ((1500, 300), "u_delta"), ((1500, 0), "u_delta")],
)
def test_operating_point_outside_envelope_names_quantity_and_range(theta, quantity):
    with pytest.raises(OutOfEnvelopeError, match=quantity) as info:
        PLANT.rhs(X, (100, 80, 75), theta)
    assert "[" in str(info.value) and "]" in str(info.value)


@pytest.mark.parametrize(
    ("u", "quantity"), [((100, 80, 10), "VGT"), ((100, 120, 75), "EGR"), ((-5, 80, 75), "throttle")]
)
def test_actuator_outside_range_is_refused(u, quantity):
    with pytest.raises(OutOfEnvelopeError, match=quantity):
        steady_state(PLANT, u, (1500, 110))


@pytest.mark.parametrize(
    "call",
    [
        lambda: PLANT.rhs([np.nan, 1e5, 0.1, 0.1], (100, 80, 75), (1500, 110)),
        lambda: PLANT.rhs(X, (100, np.nan, 75), (1500, 110)),
        lambda: PLANT.step(X, (100, 80, 75), (np.nan, 110), 0.02),
        lambda: feedforward((np.nan, 0.1), (1500, 110)),
        lambda: linearise(PLANT, X, (100, 80, 75), (1500, np.inf)),
        lambda: PLANT.rhs_batch(np.full((3, 4), np.nan), np.ones((3, 3)), np.ones((3, 2))),
    ],
)
def test_nan_is_refused(call):
    with pytest.raises(InvalidInputError, match="finite"):
        call()


def test_wrong_shapes_and_bad_step_are_refused():
    with pytest.raises(InvalidInputError, match="shape"):
        PLANT.rhs(X[:3], (100, 80, 75), (1500, 110))
    with pytest.raises(InvalidInputError, match="dt"):
        PLANT.step(X, (100, 80, 75), (1500, 110), 0.0)
    with pytest.raises(OutOfEnvelopeError, match="row 1"):
        PLANT.rhs_batch(
            np.tile(X, (2, 1)), np.tile([100, 80, 75], (2, 1)), [[1500, 110], [3000, 1]]
        )


def test_reference_out_of_physical_range_is_refused():
    with pytest.raises(InvalidInputError, match="EGR-rate reference"):
        feedforward((150e3, 1.5), (1500, 110))


def test_parameter_vector_layout_matches_names():
    from mpctune.plant import parameters

    vec = params_vector()
    params = load_parameters()
    assert vec.shape == (N_PARAMS,)
    for name in VECTOR_NAMES:
        index = getattr(parameters, "R_C_RATIO" if name == "r_c" else name.upper())
        assert vec[index] == getattr(params, name), name


def test_parameters_are_the_published_set():
    from importlib import resources

    raw = json.loads(
        resources.files("mpctune.plant")
        .joinpath("data/wahlstrom-eriksson-parameters.json")
        .read_text()
    )
    p = load_parameters()
    assert (
        p.p_amb == raw["p_amb"] and p.c_vol2 == raw["c_volVec"][1] and p.Q_c12 == raw["Q_c"][0][1]
    )
    with pytest.raises(InvalidInputError, match="tau_tc"):
        p.replace(tau_tc=float("nan"))


def test_u_nominal_schedule():
    np.testing.assert_allclose(u_nominal((900, 50)), [90, 40, 35])
    np.testing.assert_allclose(u_nominal((1200, 50)), [90, 40, 45])
    np.testing.assert_allclose(u_nominal((1900, 50)), [90, 40, 55])


def test_import_does_not_pull_web_database_or_job_stacks():
    code = (
        "import sys, mpctune.plant; "
        "bad = [m for m in ('fastapi', 'sqlalchemy', 'dbos', 'torch') if m in sys.modules]; "
        "print(','.join(bad))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
