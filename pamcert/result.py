"""The one typed result of a pamcert run, and its JSON form (schema 1).

:class:`CertificationResult` collects the output of every pipeline stage; renderers (console,
JSON, JUnit, HTML) are pure functions of it. Sections added by later stages (``sets``,
``terminal``, ``bound``, ``simulation``) appear in the JSON only when the stage ran.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from pamcert._version import __version__
from pamcert.certificate.paper_comparison import PaperComparison
from pamcert.checks import Check, Verdict, cause_rank, verdict_of
from pamcert.design.types import Design
from pamcert.jsonutil import jsonable
from pamcert.model import Model

if TYPE_CHECKING:
    from pamcert.certificate.assumptions import Assumption
    from pamcert.certificate.bound import UltimateBound
    from pamcert.certificate.lmi import LmiResult
    from pamcert.certificate.local_bound import LocalBoundResult
    from pamcert.certificate.sampled import RobustStability, SampledLocalBound
    from pamcert.certificate.terminal import TerminalSets
    from pamcert.certificate.tightening import Tightening
    from pamcert.simulation.stage import SimulationResult

__all__ = ["RESULT_SCHEMA", "CertificationResult", "gains_section", "model_section"]

RESULT_SCHEMA = 1
"""The version of the JSON result (:meth:`CertificationResult.to_dict`); it changes only when
a key changes meaning or disappears."""


def model_section(model: Model) -> dict:
    """The ``"model"`` JSON section."""
    c = model.coefficients
    return jsonable({
        "b0": c.b0,
        "b1": c.b1,
        "kw": c.kw,
        "w_max_model": c.w_max_model,
        "w_max": model.w_max,
        "spectral_radius": model.spectral_radius,
        "tracking_poles": [[z.real, z.imag] for z in model.tracking_poles],
        "eso_poles": [[z.real, z.imag] for z in model.eso_poles],
        "poles": [p.to_dict() for p in model.poles()],
        "A_zeta": model.loop.A,
        "B_zeta": model.loop.B,
        "C_zeta": model.loop.C,
        "D_zeta": model.loop.D,
    })


def gains_section(design: Design) -> dict[str, Any]:
    """The gains the certificate used: k, β and, when the file gave them, ω_c and ω_o [rad/s]
    (docs/derivation.md §16)."""
    g = design.gains
    return {"k": [float(x) for x in g.k], "beta": [float(x) for x in g.beta],
            "omega_c": g.omega_c, "omega_o": g.omega_o}


@dataclass(frozen=True)
class CertificationResult:
    """Everything one ``pamcert check`` of one design produced.

    Attributes
    ----------
    design : Design
        The validated input.
    checks : tuple of Check
        Every check of every stage, in pipeline order.
    model, lmi, tightening, terminal, bound, local_bound, simulation
        Stage results (None when the stage did not run); ``local_bound`` is the invariant
        set of the unconstrained MPC loop (docs/derivation.md §15), JSON ``bound.local``;
        ``sampled`` the stability proof of the real sampled loop (docs/derivation.md §17),
        JSON ``sampled.stability``.
    paper_vs_derivation : tuple of PaperComparison
    assumptions : tuple of Assumption
        The ledger A1–A6 (docs/derivation.md §11), with the simulation evidence.
    timings : dict
        Wall time of each stage in seconds.
    provenance : dict
        Versions, time stamp, command line (filled by the caller).
    """

    design: Design
    checks: tuple[Check, ...]
    model: Model
    lmi: LmiResult | None = None
    tightening: Tightening | None = None
    tightening_other: Tightening | None = None
    terminal: TerminalSets | None = None
    bound: UltimateBound | None = None
    local_bound: LocalBoundResult | None = None
    sampled: RobustStability | None = None
    sampled_local: SampledLocalBound | None = None
    simulation: SimulationResult | None = None
    paper_vs_derivation: tuple[PaperComparison, ...] = ()
    assumptions: tuple[Assumption, ...] = ()
    timings: dict[str, float] = field(default_factory=dict)
    provenance: dict[str, Any] = field(default_factory=dict)

    @property
    def verdict(self) -> Verdict:
        """certified / not_certified / inconclusive (see :func:`pamcert.checks.verdict_of`)."""
        return verdict_of(self.checks)

    @property
    def neglecting(self) -> list[str]:
        """Neglected assumptions the design file accepts (``[certificate] neglect``)."""
        return [a.name for a in self.assumptions if a.status == "neglected" and a.accepted]

    @property
    def simulated(self) -> bool:
        """Whether every closed-loop scenario (and the Monte Carlo table) was run: False with
        ``--no-sim``, over a budget, or without P. A design without scenarios counts as
        simulated (nothing was left out)."""
        return self.scenarios_not_run == 0 and not self.monte_carlo_not_run

    @property
    def scenarios_not_run(self) -> int:
        """Scenarios of the design whose cross-checks are missing from :attr:`checks`."""
        wanted = [s.name for s in self.design.scenarios]
        if self.simulation is None:
            return len(wanted)
        ran = {c.id.split(".")[1] for c in self.checks
               if c.id.startswith("sim.") and c.id.count(".") >= 2}
        return sum(1 for n in wanted if n not in ran)

    @property
    def monte_carlo_not_run(self) -> bool:
        """The design has a Monte Carlo table whose runs did not all finish."""
        mc = self.design.monte_carlo
        if mc is None or not self.design.scenarios:
            return False
        summary = None if self.simulation is None else self.simulation.monte_carlo
        return summary is None or summary.get("runs_completed", mc.runs) < mc.runs

    @property
    def verdict_text(self) -> str:
        """The verdict as every output prints it: ``"CERTIFIED"``, and with the scenarios not
        run ``"CERTIFIED (certificate only: 4 scenarios not run)"``; a certified design that
        neglects assumptions it lists reads ``"CERTIFIED, NEGLECTING dw"``."""
        text = {"certified": "CERTIFIED", "not_certified": "NOT CERTIFIED",
                "inconclusive": "INCONCLUSIVE"}[self.verdict]
        if self.verdict == "certified" and self.neglecting:
            text += ", NEGLECTING " + ", ".join(self.neglecting)
        if (self.verdict == "certified" and self.design.certificate.scope == "sampled-plant"
                and self.sampled_local is not None
                and self.sampled_local.levels["q_ss"].invariant):
            # what the sampled-plant proof covers (docs/derivation.md §17): the real loop near
            # the reference; how a trajectory gets there rests on the simulation
            text += " on the sampled plant near the reference; transient by simulation"
        n = self.scenarios_not_run
        if n:
            text += f" (certificate only: {n} scenario{'s' if n != 1 else ''} not run)"
        elif self.monte_carlo_not_run:
            text += " (Monte Carlo runs not all run)"
        return text

    def __repr__(self) -> str:
        counts: dict[str, int] = {}
        for c in self.checks:
            counts[c.status] = counts.get(c.status, 0) + 1
        tally = ", ".join(f"{n} {s}" for s, n in counts.items())
        sim = "simulated" if self.simulation is not None else "not simulated"
        return (f"<CertificationResult {self.design.name!r} {self.verdict}: "
                f"{len(self.checks)} checks ({tally}), {sim}>")

    def without_wall_clock(self) -> CertificationResult:
        """This result without wall-clock measurements (stage times, simulation loop and QP
        solve times): two runs on the same design give the same outputs from it, which is what
        ``SOURCE_DATE_EPOCH`` (reproducible outputs) asks for."""
        sim = None if self.simulation is None else self.simulation.without_wall_clock()
        return dataclasses.replace(self, timings={}, simulation=sim)

    def failing(self) -> list[Check]:
        """Checks that decide against certification: fail first, then inconclusive; within
        each, the root causes (``assume.*``, ``sampled.*``) first, then the certificate's stages
        in pipeline order (``sets.*``, ``terminal.*``, ...), then the simulation checks they
        explain (:func:`pamcert.checks.cause_rank`)."""
        bad = [c for c in self.checks if c.status == "fail"]
        bad.sort(key=cause_rank)
        undecided = [c for c in self.checks if c.status == "inconclusive"]
        undecided.sort(key=cause_rank)
        return bad + undecided

    def to_dict(self, *, include_trajectories: bool = False) -> dict:
        """The JSON result, schema 1."""
        src = self.design.source
        out: dict[str, Any] = {
            "schema": RESULT_SCHEMA,
            "pamcert_version": __version__,
            "design": {"name": self.design.name, "path": src.path, "sha256": src.sha256,
                       "gains": gains_section(self.design)},
            "verdict": self.verdict,
            "verdict_text": self.verdict_text,
            "scope": self.design.certificate.scope,
            "simulated": self.simulated,
            "scenarios_not_run": self.scenarios_not_run,
            "checks": [c.to_dict() for c in self.checks],
            "assumptions": [a.to_dict() for a in self.assumptions],
            "model": model_section(self.model),
            "lmi": None if self.lmi is None else self.lmi.to_dict(),
            "paper_vs_derivation": [p.to_dict() for p in self.paper_vs_derivation],
            "warnings": list(self.design.warnings),
        }
        if self.tightening is not None:
            out["sets"] = self.tightening.to_dict()
            if self.tightening_other is not None:
                out["sets"]["other_formulation"] = self.tightening_other.to_dict()
        if self.terminal is not None:
            out["terminal"] = self.terminal.to_dict()
        if self.bound is not None:
            out["bound"] = self.bound.to_dict()
        if self.local_bound is not None:
            out.setdefault("bound", {})["local"] = self.local_bound.to_dict()
        if self.sampled is not None:
            out["sampled"] = {"stability": self.sampled.to_dict()}
            if self.sampled_local is not None:
                out["sampled"]["local"] = self.sampled_local.to_dict()
        if self.simulation is not None:
            out["simulation"] = self.simulation.to_dict(
                include_trajectories=include_trajectories)
        out["timings"] = dict(self.timings)
        out["provenance"] = dict(self.provenance)
        return jsonable(out)
