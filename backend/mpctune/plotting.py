"""Figures of closed-loop step responses for notebooks (plotly).

The browser draws its figures in JavaScript (``frontend/js/plots.js``); this module draws
the same content from Python: both normalised outputs against the reference, the settling
band each feature was measured with (:func:`mpctune.features.settling.settling_bands`:
±1 % of the step around the final value), and the inputs in a second row.  It sits above
``sim`` and ``features`` in the layering (it reads responses, it imports neither module's
internals), so :meth:`mpctune.sim.StepResponse.plot` imports it lazily.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Protocol

import numpy as np
from numpy.typing import NDArray

from mpctune.errors import InvalidInputError
from mpctune.features import EXTENDED, FeatureSet
from mpctune.features.settling import settling_bands

if TYPE_CHECKING:
    import plotly.graph_objects as go

FloatArray = NDArray[np.float64]

OUTPUT_TITLES = ("boost pressure p_im (normalised)", "EGR rate F_egr (normalised)")
INPUT_NAMES = ("throttle", "EGR valve", "VGT")
#: One colour per response (before/after ...), one dash style per input.
COLOURS = ("#0b5cad", "#a3410f", "#2c7a3f", "#6b3fa0", "#555555")
INPUT_DASH = ("solid", "dash", "dot")
BAND_OPACITY = 0.15


class PlottableResponse(Protocol):
    """What a figure needs of a response (:class:`mpctune.sim.StepResponse` has it)."""

    @property
    def t(self) -> FloatArray: ...

    @property
    def y_norm(self) -> FloatArray: ...

    @property
    def u(self) -> FloatArray: ...


def response_figure(
    responses: PlottableResponse | Sequence[PlottableResponse],
    *,
    labels: Sequence[str] | None = None,
    title: str | None = None,
    feature_set: FeatureSet = EXTENDED,
) -> go.Figure:
    """Figure of one or several step responses (e.g. before and after tuning).

    Parameters
    ----------
    responses : StepResponse or sequence of StepResponse
        Each with ``t`` (n,) [s], ``y_norm`` (n, 2) and ``u`` (n, 3) [% open].
    labels : sequence of str, optional
        Legend name of each response (default ``"response 1"`` …).
    title : str, optional
    feature_set : FeatureSet
        Whose settling band is drawn (its ``params.band``, 1 % by default).

    Returns
    -------
    plotly.graph_objects.Figure
        Row 1: the normalised boost and EGR rate (0 at the step, 1 = reference; the dashed
        reference line, each response's settling band shaded); row 2: the inputs [% open].

    Examples
    --------
    >>> from mpctune.mpc import Weights
    >>> from mpctune.plant import default_regions
    >>> from mpctune.sim import step_response
    >>> fig = response_figure(step_response(default_regions()[5], Weights.default()))
    >>> len(fig.data) > 0
    True
    """
    from plotly.subplots import make_subplots

    items = [responses] if not isinstance(responses, Sequence) else list(responses)
    if not items:
        raise InvalidInputError("response_figure needs at least one response")
    names = list(labels) if labels is not None else [f"response {k + 1}" for k in range(len(items))]
    if len(names) != len(items):
        raise InvalidInputError(f"{len(names)} labels for {len(items)} responses")
    fig = make_subplots(
        rows=2,
        cols=2,
        specs=[[{}, {}], [{"colspan": 2}, None]],
        subplot_titles=(*OUTPUT_TITLES, "inputs [% open]"),
        vertical_spacing=0.14,
    )
    t_end = max(float(np.asarray(r.t)[-1]) for r in items)
    for col in (1, 2):
        fig.add_trace(_reference_trace(t_end, show=col == 1), row=1, col=col)
    for k, (resp, name) in enumerate(zip(items, names, strict=True)):
        _add_response(fig, resp, name, COLOURS[k % len(COLOURS)], feature_set)
    fig.update_xaxes(title_text="t [s]", row=2, col=1)
    fig.update_layout(title=title, height=620, legend={"orientation": "h", "y": -0.12})
    return fig


def _reference_trace(t_end: float, *, show: bool) -> go.Scatter:
    import plotly.graph_objects as go

    return go.Scatter(
        x=[-0.2, 0.0, 0.0, t_end],
        y=[0.0, 0.0, 1.0, 1.0],
        mode="lines",
        name="reference",
        legendgroup="reference",
        showlegend=show,
        line={"color": "#1b1f24", "width": 1.5, "dash": "dash"},
        hoverinfo="skip",
    )


def _add_response(
    fig: go.Figure, resp: PlottableResponse, name: str, colour: str, feature_set: FeatureSet
) -> None:
    import plotly.graph_objects as go

    t = np.asarray(resp.t, dtype=np.float64)
    y = np.asarray(resp.y_norm, dtype=np.float64)
    u = np.asarray(resp.u, dtype=np.float64)
    if y.ndim != 2 or y.shape != (t.size, 2) or u.shape != (t.size, 3):
        raise InvalidInputError(
            f"a response needs t (n,), y_norm (n, 2), u (n, 3); got {t.shape}, {y.shape}, {u.shape}"
        )
    bands = settling_bands(t, y, feature_set.params)
    for j, band in enumerate(bands):
        lo, hi = band.centre - band.half_width, band.centre + band.half_width
        fig.add_trace(
            go.Scatter(
                x=[t[0], t[-1], t[-1], t[0], t[0]],
                y=[lo, lo, hi, hi, lo],
                fill="toself",
                mode="lines",
                line={"width": 0},
                fillcolor=colour,
                opacity=BAND_OPACITY,
                name=f"{name}: ±{100 * band.half_width:g} % settling band",
                legendgroup=name,
                showlegend=j == 0,
                hoverinfo="skip",
            ),
            row=1,
            col=j + 1,
        )
        fig.add_trace(
            go.Scatter(
                x=t,
                y=y[:, j],
                mode="lines",
                name=name,
                legendgroup=name,
                showlegend=j == 0,
                line={"color": colour, "width": 2},
            ),
            row=1,
            col=j + 1,
        )
    for i, input_name in enumerate(INPUT_NAMES):
        fig.add_trace(
            go.Scatter(
                x=t,
                y=u[:, i],
                mode="lines",
                name=f"{name}: {input_name}",
                legendgroup=name,
                line={"color": colour, "width": 1.5, "dash": INPUT_DASH[i]},
                line_shape="hv",
            ),
            row=2,
            col=1,
        )
