"""A sweep file → the engine → the Parquet dataset (what ``pamcert sweep`` runs).

The base design is validated once with :func:`pamcert.load_design` (a broken base is a
:class:`~pamcert.errors.DesignFileError` before any worker starts); its parsed TOML data
travels with every chunk, each point as a small override dict. A point's identity is the hash
of the base key (the base data, ``simulate``, ``scenario``, the QP solver and the pamcert
version) and its overrides, so re-running the same sweep skips what is stored.
"""

from __future__ import annotations

import os
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pamcert
from pamcert.errors import DesignFileError
from pamcert.progress import Progress
from pamcert.sweep.evaluate import make_base

if TYPE_CHECKING:
    from pamcert.sweep.engine import Chunking

__all__ = ["EVALUATE", "base_of", "run_points"]

#: The worker function, by name (the workers import it; pamcert must be installed there).
EVALUATE = "pamcert.sweep.evaluate:evaluate_point"


def base_of(path: str | os.PathLike[str], *, simulate: bool = False,
            scenario: str | None = None, qp_solver: str = "daqp"
            ) -> tuple[dict[str, Any], Any, str]:
    """The chunk payload of a base design, its validated Design and the sweep's base key.

    Raises
    ------
    pamcert.errors.DesignFileError
        The base design file does not load.
    """
    from pamcert.sweep.engine import content_hash

    design = pamcert.load_design(path)
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:  # load_design read it a moment ago
        raise DesignFileError(f"cannot read: {exc}", path=os.fspath(path)) from None
    if scenario is not None and scenario not in {s.name for s in design.scenarios}:
        raise DesignFileError(f"no scenario named {scenario!r} (the design has "
                              f"{[s.name for s in design.scenarios]})", path=os.fspath(path),
                              key="scenario")
    base = make_base(data, name=design.name, simulate=simulate, scenario=scenario,
                     qp_solver=qp_solver)
    key = content_hash({"base": base, "pamcert": pamcert.__version__})
    return base, design, key


def run_points(base: dict[str, Any], base_key: str, points: Sequence[dict[str, Any]],
               out_dir: str | os.PathLike[str], *, resume: bool = True,
               scheduler: str | None = None, workers: int | None = None,
               serial: bool = False, client: Any = None,
               progress: Progress | None = None, chunking: Chunking | None = None) -> Any:
    """Certify ``points`` through the engine; returns its :class:`SweepResult`.

    ``client`` (kept open) > ``scheduler`` > ``serial`` > a private LocalCluster of
    ``workers`` (:class:`pamcert.sweep.engine.Execution`); ``chunking`` is a
    :class:`pamcert.sweep.engine.Chunking` (default adaptive).

    Raises
    ------
    pamcert.sweep.engine.SweepInterrupted
        Ctrl-C (finished chunks are kept).
    """
    from pamcert.sweep.engine import Execution, run_sweep

    return run_sweep(EVALUATE, base, points, out_dir, base_key=base_key, resume=resume,
                     execution=Execution(client=client, scheduler_address=scheduler,
                                         n_workers=workers, serial=serial),
                     chunking=chunking, progress=progress)
