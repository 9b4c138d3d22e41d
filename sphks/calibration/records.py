"""The calibration's records: what one measurement of a layout gives the loop
(``Measured``), a regime verdict (``Verdict``), one iterate of the history (``Iterate``),
what the loop ends with (``Outcome``), a confirmation (``Confirmation``; several
conditions: ``ConditionConfirmation`` each) and what a calibration produced (``Result``)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import TYPE_CHECKING, NamedTuple

if TYPE_CHECKING:
    from ..calibration_settings import Settings
    from ..geometry.roughness import RoughnessLayout
    from .steady import SteadyFlow


class Measured(NamedTuple):
    """What an ``evaluate`` callback returns for a layout (SI units).

    manning_n: the n the optimiser steers by (``Settings.objective``); uniform_n: the
    bed-slope n R^(2/3) S^(1/2) / V of the same window, for the report. accelerating: the
    flow was not steady and far from uniform flow, still speeding up (the walls held less
    than ``1 - RUNAWAY_IMBALANCE`` of the driving weight over the window). n_error and
    half_width: the ensemble's relative standard error and 95 % half-width
    (``ensemble.summarise``); replica_n, replica_regimes (comma-separated) and verdict
    (``ensemble.regime_verdict``): each replica's n and cavity regime, and whether they
    agree."""

    manning_n: float
    bulk_velocity: float = math.nan
    depth: float = math.nan
    energy_slope: float = math.nan
    steady: bool = True
    simulated: float = 0.0
    uniform_n: float = math.nan
    n_error: float = math.nan
    accelerating: bool = False
    cavity_regime: str = ""
    cavity_exchange_rate: float = math.nan
    half_width: float = math.nan
    replica_n: tuple = ()
    replica_regimes: str = ""
    verdict: str = ""
    conditions: tuple = ()   # several conditions: each one's ``Measured`` (``conditions``)

    @property
    def ambiguous(self) -> bool:
        """The replicas settled in different cavity regimes or their n are bimodal."""
        return Verdict.of(self.verdict).ambiguous


@dataclass(frozen=True)
class Verdict:
    """An ensemble's regime verdict (``ensemble.regime_verdict``): "single", or
    "mixed regimes: ..." (labels that differ, n in one spread: one flow), or "ambiguous: why"
    (their n bimodal: two flows); the
    text is what the reports and lines show."""

    text: str = ""

    @classmethod
    def of(cls, text) -> Verdict:
        """The verdict of a text as records hold it ("" or None: no verdict)."""
        return cls(str(text or ""))

    @property
    def ambiguous(self) -> bool:
        return self.text.startswith("ambiguous")


class ConditionIterate(NamedTuple):
    """One condition's part of an iterate of several conditions (SI units): its bed slope S,
    flow depth H (m; None without a depth list), target n, n (the steered one), relative
    error (n - target) / target, 95 % half-width / n, V (m/s) and regime verdict."""

    slope: float
    depth: float | None
    target_n: float
    manning_n: float
    error: float
    half_width: float
    bulk_velocity: float
    verdict: str = ""


# the reports' flat layout of ``Iterate.conditions``: one field per ConditionIterate field
# (condition_verdict: the verdicts " | "-separated, "-" for none; condition_depth empty
# without a depth list)
FLAT_CONDITION = dict(condition_slope="slope", condition_depth="depth",
                      condition_target_n="target_n", condition_n="manning_n",
                      condition_error="error", condition_half_width="half_width",
                      condition_bulk_velocity="bulk_velocity", condition_verdict="verdict")


class Iterate(NamedTuple):
    """One iterate of the history (SI units; gradients in 1/m, NaN when not computed).

    runaway: the layout held no uniform flow (still speeding up below the target after a
    settling spin-up). The reports hold it flat (``flat``, read back by ``of_flat``)."""

    iteration: int
    elevation: float
    spacing: float
    manning_n: float
    relative_error: float
    n_error: float
    uniform_n: float
    bulk_velocity: float
    depth: float
    energy_slope: float
    steady: bool
    runaway: bool
    dn_de: float
    dn_ds: float
    gradient_source: str
    wall_seconds: float
    simulated: float
    cavity_regime: str = ""                 # analysis.cavity: confined, flushing, no cavities
    cavity_exchange_rate: float = math.nan  # 1/s
    n_half_width: float = math.nan          # the 95 % interval's half-width / n
    replica_n: tuple = ()                   # each replica's n (the steered one)
    replica_regimes: str = ""               # each replica's cavity regime, comma-separated
    regime_verdict: str = ""                # ensemble.regime_verdict: single, mixed regimes or ambiguous
    # several conditions (calibration.slopes, depths): the fields above are the condition
    # furthest from its target; each condition's ``ConditionIterate``, in the order of
    # ``Settings.conditions`` (depth by depth, each depth's slopes); () for one condition
    conditions: tuple[ConditionIterate, ...] = ()
    wall_roughness: float = 0.0             # m, the log-law wall's k_s (Settings.control)
    dn_dks: float = math.nan                # 1/m, dn/dk_s when the wall control moves
    # 1/m, the 95 % half-widths of dn/de and dn/ds: the adjoint's over B replicas (t at B - 1)
    dn_de_half_width: float = math.nan
    dn_ds_half_width: float = math.nan


    def flat(self) -> dict:
        """The iterate as the reports hold it (field -> value): ``conditions`` as the
        ``condition_*`` fields of ``FLAT_CONDITION`` in its place (none for one condition)."""
        out = {}
        for name, value in zip(self._fields, self):
            if name != "conditions":
                out[name] = value
            elif value:
                depths = tuple(c.depth for c in value)
                out.update({flat: tuple(getattr(c, attribute) for c in value)
                            for flat, attribute in FLAT_CONDITION.items()},
                           condition_depth=() if None in depths else depths,
                           condition_verdict=" | ".join(c.verdict or "-" for c in value))
        return out

    @classmethod
    def of_flat(cls, values: dict) -> Iterate:
        """The iterate of its reports' form (``flat``; fields a report lacks take their
        defaults, fields the record does not have are left out)."""
        own = {k: v for k, v in values.items() if k in cls._fields and k != "conditions"}
        slopes = values.get("condition_slope") or ()
        if slopes:
            depths = values.get("condition_depth") or [None] * len(slopes)
            verdicts = str(values.get("condition_verdict", "")).split(" | ")
            each = {attribute: values[flat] for flat, attribute in FLAT_CONDITION.items()
                    if attribute not in ("depth", "verdict")}
            own["conditions"] = tuple(
                ConditionIterate(**{f: v[k] for f, v in each.items()}, depth=depths[k],
                                 verdict="" if k >= len(verdicts) or verdicts[k] == "-"
                                 else verdicts[k])
                for k in range(len(slopes)))
        return cls(**own)


class Outcome(NamedTuple):
    """The optimiser's result: history, last layout, whether it converged and why.

    reachable: (low, high) n when the target is out of reach (several conditions: of the
    condition whose flow runs away, named in ``status``); edge: True when the low end is
    the edge of uniform flow (``values`` is then the edge's layout), False when both ends
    were measured at the bounds.
    """

    history: list
    values: dict
    converged: bool
    status: str
    reachable: tuple | None
    edge: bool = False


@dataclass(frozen=True)
class Round:
    """A confirmation before the last one, followed by a Newton step on ln n (the wall
    control's ``confirm_rounds``): its k_s (m), n, 95 % half-width, relative error, V (m/s)."""

    wall_roughness: float
    manning_n: float
    half_width: float
    relative_error: float
    bulk_velocity: float


NAN = math.nan


@dataclass(frozen=True)
class Confirmation:
    """A confirmation's numbers (``confirm.confirmation_summary``; SI units): replica 0's
    ``SteadyFlow.summary`` (the profile verdict and, with cavities, the ``cavity_*``
    columns: None without) with the ensemble's mean n (``manning_n``), n_f, V, H, S_f,
    dilation and drifts, its standard error, 95 % half-width and interval (and where the
    spread came from), each replica's n, n_f and cavity regime, the regime verdict, the
    mean's relative error from the target, and the earlier ``rounds``. ``extra``: (name,
    value) of summary fields this record does not name. ``as_dict`` is the reports' form."""

    manning_n: float = NAN
    bulk_velocity: float = NAN
    depth: float = NAN
    dilation: float = NAN
    hydraulic_radius: float = NAN
    bed_shear: float = NAN
    energy_slope: float = NAN
    friction_n: float = NAN
    manning_error: float = NAN
    friction_error: float = NAN
    velocity_drift: float = NAN
    energy_drift: float = NAN
    steady: bool = True
    window: float = NAN
    simulated: float = NAN
    profile_shape: str = ""
    profile_verdict_reasons: str = ""
    cavity_regime: str | None = None   # the cavity_* columns (analysis.cavity), None: none
    cavity_residence_time: float | None = None
    cavity_residence_bound: str | None = None
    cavity_exchange_rate: float | None = None
    cavity_exchanges: float | None = None
    cavity_replaced_fraction: float | None = None
    cavity_mean_count: float | None = None
    cavity_exits: int | None = None
    cavity_window: float | None = None
    cavity_top: float | None = None
    standard_error: float = NAN
    half_width: float = NAN
    relative_half_width: float = NAN
    interval_low: float = NAN
    interval_high: float = NAN
    interval_source: str = ""
    replicas: int = 1
    replica_n: tuple = ()
    replica_friction_n: tuple = ()
    replica_regimes: tuple = ()
    regime_verdict: str = ""
    relative_error: float = NAN
    rounds: tuple[Round, ...] = ()
    extra: tuple = ()

    @classmethod
    def of(cls, values: dict, **more) -> Confirmation:
        """The record of a confirmation's numbers (``values`` and ``more``, name -> value;
        lists become tuples, ``rounds`` dicts ``Round``); names it does not have go to
        ``extra``."""
        values = dict(values, **more)
        names = {f.name for f in fields(cls)} - {"extra"}
        known = {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()
                 if k in names}
        known["rounds"] = tuple(r if isinstance(r, Round) else Round(**r)
                                for r in known.get("rounds", ()))
        return cls(**known, extra=tuple((k, v) for k, v in values.items() if k not in names))

    @property
    def ambiguous(self) -> bool:
        """The replicas settled in different cavity regimes or their n are bimodal."""
        return Verdict.of(self.regime_verdict).ambiguous

    def as_dict(self) -> dict:
        """The confirmation as the reports hold it (name -> value, lists as lists): the
        ``cavity_*`` columns only where measured (not None), ``rounds`` only after earlier
        rounds."""
        out = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "extra" or f.name.startswith("cavity_") and value is None:
                continue
            if f.name == "rounds":
                if value:
                    out["rounds"] = [asdict(r) for r in value]
                continue
            out[f.name] = list(value) if isinstance(value, tuple) else value
        out.update(self.extra)
        return out


@dataclass(frozen=True)
class ConditionConfirmation(Confirmation):
    """A condition's confirmation (several conditions): its numbers, with the condition's
    depth H (m; the cell's geometry.depth, where ``depth`` is the flow's), bed slope and
    target n."""

    condition_depth: float = NAN
    slope: float = NAN
    target_n: float = NAN

    def as_dict(self) -> dict:
        out = super().as_dict()
        for name in ("condition_depth", "slope", "target_n"):   # after the numbers
            out[name] = out.pop(name)
        return out


@dataclass(frozen=True)
class Result:
    """What a calibration produced (see ``report.write_report``); built once (a later
    stage makes a new one with ``dataclasses.replace``)."""

    settings: Settings
    history: list[Iterate]
    layout: RoughnessLayout
    achieved_n: float
    converged: bool
    status: str
    confirmation: Confirmation | None = None
    reachable: tuple[float, float] | None = None
    flow: SteadyFlow | None = None
    wall_seconds: float = 0.0
    conditions: tuple[ConditionConfirmation, ...] = ()   # several conditions: each one's
    # confirmation; ``confirmation`` is then the condition furthest from its target
    depth_flows: tuple = ()         # several depths: each depth's last flow (``flow`` None)
    control: str = "rows"           # what moved: "rows" or "wall_roughness" (Settings.moved)
    wall_roughness: float = 0.0     # m, the log-law wall's k_s of the result

    def layout_dict(self) -> dict:
        """What the bed is: the rows' e and s (m); with the wall control the rows are
        parked below the bed (a smooth bed, e and s None) and the wall's k_s (m) is the
        answer."""
        if self.control == "wall_roughness":
            return dict(rows="parked", elevation=None, spacing=None,
                        wall_roughness=self.wall_roughness)
        return dict(rows="raised", elevation=self.layout.elevation, spacing=self.layout.spacing)

    def as_dict(self) -> dict:
        """The result as plain data (the report's JSON): target, the confirmation
        ensemble's mean n, interval, replicas' n and regimes (also under
        ``confirmation``), the layout, the history."""
        c = self.confirmation.as_dict() if self.confirmation is not None else {}
        confirmed = dict(target_n=self.settings.target_n, confirmed_n=c.get("manning_n"),
                         confirmed_interval=[c.get("interval_low"), c.get("interval_high")],
                         confirmed_replicas=_replicas(c),
                         regime_verdict=c.get("regime_verdict"))
        if self.conditions:
            confirmed["conditions"] = [dict(
                depth=k.condition_depth, slope=k.slope, target_n=k.target_n,
                confirmed_n=k.manning_n, confirmed_interval=[k.interval_low, k.interval_high],
                relative_error=k.relative_error, relative_half_width=k.relative_half_width,
                confirmed_replicas=_replicas(k.as_dict()), regime_verdict=k.regime_verdict,
                confirmation=k.as_dict()) for k in self.conditions]
        return dict(confirmed, settings=asdict(self.settings),
                    history=[it.flat() for it in self.history],
                    layout=self.layout_dict(),
                    achieved_n=self.achieved_n, converged=self.converged, status=self.status,
                    confirmation=c,
                    reachable=None if self.reachable is None else list(self.reachable),
                    wall_seconds=self.wall_seconds, control=self.control,
                    wall_roughness=self.wall_roughness)


def _replicas(c: dict) -> list[dict]:
    """Each replica's n and cavity regime of a confirmation's numbers (``as_dict``)."""
    return [dict(manning_n=n, cavity_regime=r) for n, r in
            zip(c.get("replica_n", []), c.get("replica_regimes", []))]
