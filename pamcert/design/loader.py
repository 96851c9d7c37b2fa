"""Design files (schema 1): read, parse, validate -> :class:`pamcert.design.types.Design`.

The load & validate stage of the pipeline. A design file is TOML (read with :mod:`tomllib`),
at most :data:`MAX_FILE_BYTES`, validated by the pydantic models of
:mod:`pamcert.design.schema`, which reject unknown keys. Every physical quantity is a number in
SI units or a string with a unit (``"15 deg"``, ``"1 kPa"``, ``"10 ms"``, ``"30 deg/s"``,
``"100 deg/s^2"``) read by :func:`pamcert.design.units.to_si`; angles come out in radians. All
problems of a file are reported together in one :class:`~pamcert.errors.DesignFileError` whose
message lists each one as ``key.path: expected ..., got ...``; its ``key`` and ``line`` are those
of the first problem in the file (:mod:`pamcert.design.problems`; lines from
:mod:`pamcert.design.keylines`). ``[[scenario]]`` and ``[monte_carlo]`` are read by
:mod:`pamcert.design.scenario`.

Examples
--------
>>> d = parse_design(example_design_text(), name="example.toml")
>>> round(d.constraints.s1_max, 6), d.T, d.plant.p0
(0.261799, 0.01, 1000.0)
>>> d.source.key_lines["constraints.s1_max"] > d.source.key_lines["constraints"]
True
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import os
import re
import stat
import tomllib
from collections.abc import Mapping

import numpy as np
from pydantic import ValidationError

from pamcert.design.example import example_design_text
from pamcert.design.falsify_table import parse_falsify
from pamcert.design.fields import is_number
from pamcert.design.keylines import KeyLineScanner, flatten_values
from pamcert.design.keylines import scan as scan_text
from pamcert.design.problems import Problem, problems_to_error, validation_error_to_design_error
from pamcert.design.scenario import parse_monte_carlo, parse_scenarios
from pamcert.design.schema import DesignFileModel, design_json_schema
from pamcert.design.types import (
    CertificateSettings,
    Constraints,
    Design,
    Gains,
    MonteCarlo,
    MPCSettings,
    Plant,
    Requirements,
    Source,
    TomlValue,
    TrackingDifferentiator,
)
from pamcert.design.units import describe_value
from pamcert.errors import DesignFileError
from pamcert.plant import coefficients

__all__ = [
    "MAX_FILE_BYTES",
    "design_json_schema",
    "load_design",
    "nominal_b0",
    "parse_design",
    "parse_design_data",
    "parse_design_text",
]

#: Largest design file accepted, in bytes (1 MiB).
MAX_FILE_BYTES = 1024 * 1024


_TOML_POS = re.compile(r"\s*\(at line (\d+), column (\d+)\)\s*$")
_TOML_END = re.compile(r"\s*\(at end of document\)\s*$")


def _syntax_error(
    exc: Exception, text: str, path: str, scan: KeyLineScanner
) -> DesignFileError:
    msg = str(exc)
    line = column = None
    m = _TOML_POS.search(msg)
    if m:
        line, column = int(m.group(1)), int(m.group(2))
        msg = msg[: m.start()]
    at_end = _TOML_END.search(msg) is not None
    if at_end:
        msg = _TOML_END.sub("", msg) + " (at end of document)"
        lines = text.split("\n")
        line, column = len(lines), len(lines[-1]) + 1
    key = None  # a best-effort hint from the scanner: a duplicate, or a key on that line
    if msg.startswith(("Cannot overwrite", "Cannot declare")) and scan.duplicates:
        key, line = scan.duplicates[0]
        column = None
    elif at_end and scan.lines:
        last = max(scan.lines.values())
        key = min((k for k, n in scan.lines.items() if n == last), key=len)
    elif line is not None:
        on_line = [k for k, n in scan.lines.items() if n == line]
        if on_line:
            key = max(on_line, key=len)
    return DesignFileError(
        f"TOML syntax error: {msg}", path=path, key=key, line=line, column=column
    )


def _warnings(d: Design, written: Mapping[str, TomlValue]) -> tuple[str, ...]:
    out: list[str] = []
    c = d.constraints
    angles = {
        "constraints.s1_max": c.s1_max,
        "constraints.r_max.0": float(c.r_max[0]),
        "constraints.eps_max.0": float(c.eps_max[0]),
        "requirements.tracking_error_max": d.requirements.tracking_error_max,
        "requirements.tracking_error_max_moving": d.requirements.tracking_error_max_moving,
    }
    for sc in d.scenarios:
        ref = sc.reference
        angles[f"{sc.key}.reference.value"] = ref.value if ref.kind == "step" else None
        angles[f"{sc.key}.reference.amplitude"] = ref.amplitude if ref.kind == "sine" else None
        angles[f"{sc.key}.reference.offset"] = ref.offset
        for j, v in enumerate(ref.values if ref.kind == "steps" else ()):
            angles[f"{sc.key}.reference.values.{j}"] = v
        angles[f"{sc.key}.initial.s.0"] = sc.s0[0]
    for key, x in angles.items():
        if x is None or abs(x) <= 2 * math.pi:
            continue
        raw = written.get(key)
        if is_number(raw):
            out.append(
                f'{key} = {raw} is read as {raw} rad (SI), more than a full turn; '
                f'did you mean "{raw} deg"?'
            )
        else:
            hint = "" if "deg" in str(raw) else "; did you mean deg?"
            out.append(
                f"{key} = {describe_value(raw)} is {x:.4g} rad, more than a full turn (2π rad)"
                f"{hint}"
            )
    rates = {
        "constraints.s2_max": ("deg/s", "rad/s"),
        "constraints.r_max.1": ("deg/s", "rad/s"),
        "constraints.eps_max.1": ("deg/s", "rad/s"),
        "constraints.eps_max.2": ("deg/s^2", "rad/s^2"),
        "constraints.w_max": ("deg/s^2", "rad/s^2"),
        "constraints.dw_max": ("deg/s^3", "rad/s^3"),
        "td.r": ("deg/s^2", "rad/s^2"),
    }
    for key, (deg, rad) in rates.items():
        raw = written.get(key)
        if is_number(raw) and abs(raw) > 1e4:
            out.append(
                f"{key} = {raw} is a bare number, read as {raw} {rad} (SI); "
                f'if you meant degrees write "{raw} {deg}"'
            )
    if d.td.h0 < d.T:
        out.append(
            f"td.h0 = {d.td.h0:g} s is shorter than the sampling period T = {d.T:g} s; "
            "Han's TD normally uses h0 >= T"
        )
    return tuple(out)


def _cross_checks(m: DesignFileModel) -> list[Problem]:
    problems = []
    p = m.plant
    if not 3 * p.L0**2 - p.b**2 > 0:
        problems.append(
            (
                "plant.b",
                f"3 L0² − b² must be > 0 so that b0 > 0 (eq. 2); got L0 = {p.L0:g} m, "
                f"b = {p.b:g} m (b must be < √3·L0 = {math.sqrt(3) * p.L0:g} m)",
            )
        )
    if p.range is not None:
        for name, rng in p.range.model_dump().items():
            if rng is None:
                continue
            lo, hi = rng
            nominal = getattr(p, name)
            if not lo <= hi:
                problems.append((f"plant.range.{name}",
                                 f"a range [lo, hi] needs lo <= hi; got [{lo:g}, {hi:g}] (SI)"))
            elif not lo <= nominal <= hi:
                problems.append((
                    f"plant.range.{name}",
                    f"the range [{lo:g}, {hi:g}] (SI) must contain the nominal value "
                    f"plant.{name} = {nominal:g}, which the controller keeps"))
        rb = p.range.b if p.range.b is not None else (p.b, p.b)
        rl = p.range.L0 if p.range.L0 is not None else (p.L0, p.L0)
        if not 3 * rl[0] ** 2 - rb[1] ** 2 > 0:
            problems.append(("plant.range", "3 L0² − b² must be > 0 over the whole box (b0 > 0): "
                             f"with L0 >= {rl[0]:g} m, b <= {rb[1]:g} m it is not"))
    crt = m.certificate
    both = sorted(set(crt.neglect) & set(crt.given))
    if both:
        problems.append(("certificate.given",
                         f"{', '.join(both)} cannot be both given and neglected"))
    return problems


def nominal_b0(R: float, l: float, L0: float, b: float, m: float, k0: float,  # noqa: E741
               N: int) -> float:
    """The input gain b0 = R̃ k0 (3 L0² − b²) / (2π N² m l̃²) of eq. (2) (docs/derivation.md §1).

    Examples
    --------
    >>> round(nominal_b0(0.1, 0.3, 0.3, 0.3, 1.0, 100.0, 8), 7)
    0.0497359
    """
    return coefficients(dict(R=R, l=l, L0=L0, b=b, p0=1.0, m=m, g=1.0, k0=k0, N=N)).b0


def _gains(m: DesignFileModel) -> Gains:
    """Raw gains, or the bandwidth map of docs/derivation.md §16 with the nominal b0."""
    g, p = m.gains, m.plant
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):  # checked by the caller
        b0 = np.float64(nominal_b0(p.R, p.l, p.L0, p.b, p.m, p.k0, p.N))
        if g.omega_c is not None:
            wc = np.float64(g.omega_c)
            k = np.array([wc**2 / b0, 2 * wc / b0])
        else:
            k = np.array(g.k)
        if g.omega_o is not None:
            w = np.float64(g.omega_o)
            beta = np.array([3 * w, 3 * w**2, w**3])
        else:
            beta = np.array(g.beta)
    return Gains(k=k, beta=beta, omega_c=g.omega_c, omega_o=g.omega_o)


def _build(text: str, raw_bytes: bytes, path: str) -> Design:
    scan = scan_text(text)  # first: it bounds the nesting and arrays tomllib and pydantic see
    if scan.too_large is not None:
        big = scan.too_large
        raise DesignFileError(big.message, path=path, key=big.key, line=big.line)
    try:
        data = tomllib.loads(text)
    except RecursionError:
        raise DesignFileError("TOML nesting too deep", path=path) from None
    except ValueError as exc:  # tomllib.TOMLDecodeError, or a huge integer literal
        raise _syntax_error(exc, text, path, scan) from None
    return _build_data(data, scan.lines, raw_bytes, path)


def _build_data(data: dict, key_lines: Mapping[str, int], raw_bytes: bytes, path: str) -> Design:
    try:
        model = DesignFileModel.model_validate(data)
    except ValidationError as exc:
        raise validation_error_to_design_error(
            exc, path=path, key_lines=key_lines, model=DesignFileModel
        ) from None
    except RecursionError:
        raise DesignFileError("design file nested too deeply", path=path) from None
    problems = _cross_checks(model)
    if problems:
        raise problems_to_error(problems, path=path, key_lines=key_lines)
    gains = _gains(model)
    bad = [(key, f"{what} {vals} from {key} = {describe_value(data['gains'][leaf])} are not "
                 "finite numbers; give a smaller bandwidth")
           for key, leaf, what, vals in (("gains.omega_c", "omega_c", "k =", gains.k),
                                         ("gains.omega_o", "omega_o", "beta =", gains.beta))
           if getattr(model.gains, leaf) is not None and not np.all(np.isfinite(vals))]
    if bad:
        raise problems_to_error(bad, path=path, key_lines=key_lines)

    c = model.constraints
    raw_scenarios = [dict(s) for s in (model.scenario or [])]
    plant_range = {} if model.plant.range is None else {
        k: (float(v[0]), float(v[1])) for k, v in model.plant.range.model_dump().items()
        if v is not None}
    scenarios = parse_scenarios(raw_scenarios, path=path, key_lines=key_lines,
                                plant_range=plant_range)
    monte_carlo: MonteCarlo | None = None
    if model.monte_carlo is not None:
        monte_carlo = parse_monte_carlo(dict(model.monte_carlo), scenarios, path=path,
                                        key_lines=key_lines)

    falsify = parse_falsify(None if model.falsify is None else dict(model.falsify), scenarios,
                            Constraints(s1_max=c.s1_max, s2_max=c.s2_max, u_max=c.u_max,
                                        w_max=c.w_max, r_max=np.array(c.r_max),
                                        eps_max=np.array(c.eps_max), dw_max=c.dw_max,
                                        ref_max=None if c.ref_max is None
                                        else np.array(c.ref_max)),
                            path=path, key_lines=key_lines)
    written = flatten_values(data)
    source = Source(
        path=path,
        sha256=hashlib.sha256(raw_bytes).hexdigest(),
        key_lines=key_lines,
        as_written=written,
    )
    design = Design(
        name=model.design.name,
        description=model.design.description,
        plant=Plant(
            R=model.plant.R,
            l=model.plant.l,
            L0=model.plant.L0,
            b=model.plant.b,
            p0=model.plant.p0,
            m=model.plant.m,
            g=model.plant.g,
            k0=model.plant.k0,
            N=model.plant.N,
        ),
        T=model.sampling.T,
        constraints=Constraints(
            s1_max=c.s1_max,
            s2_max=c.s2_max,
            u_max=c.u_max,
            w_max=c.w_max,
            r_max=np.array(c.r_max),
            eps_max=np.array(c.eps_max),
            dw_max=c.dw_max,
            du_max=c.du_max,
            ref_max=None if c.ref_max is None else np.array(c.ref_max),
        ),
        gains=gains,
        td=TrackingDifferentiator(
            r=model.td.r, h0=model.td.h0 if model.td.h0 is not None else model.sampling.T
        ),
        mpc=MPCSettings(
            horizon=model.mpc.horizon,
            Q=model.mpc.Q,
            R=model.mpc.R,
            formulation=model.mpc.formulation,  # type: ignore[arg-type]  # a choice_type
            initial_state=model.mpc.initial_state,  # type: ignore[arg-type]
        ),
        requirements=Requirements(
            tracking_error_max=model.requirements.tracking_error_max,
            tracking_error_max_moving=model.requirements.tracking_error_max_moving,
            settle_time=model.requirements.settle_time,
            du_max=model.requirements.du_max,
        ),
        scenarios=scenarios,
        monte_carlo=monte_carlo,
        source=source,
        plant_range=plant_range,
        certificate=CertificateSettings(
            scope=model.certificate.scope,  # type: ignore[arg-type]  # a choice_type
            neglect=tuple(model.certificate.neglect),
            given=tuple(model.certificate.given),
        ),
        falsify=falsify,
    )
    return dataclasses.replace(design, warnings=_warnings(design, written))


def _decode(raw: bytes, path: str) -> str:
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise DesignFileError(
            f"not UTF-8 text (invalid byte at offset {exc.start}); a design file is TOML",
            path=path,
        ) from None
    return text[1:] if text.startswith("\ufeff") else text


def _too_big(size: int) -> str:
    return f"file is {size} bytes; design files are limited to 1 MiB ({MAX_FILE_BYTES} bytes)"


def parse_design_text(text: str, path: str = "<string>") -> Design:
    """Validate a design given as TOML text (same checks as :func:`load_design`).

    Parameters
    ----------
    text : str
        The TOML document.
    path : str
        Name used in messages and in ``Design.source.path``.

    Returns
    -------
    Design
        ``source.sha256`` is that of the UTF-8 encoding of ``text``.

    Raises
    ------
    pamcert.errors.DesignFileError
    """
    if not isinstance(text, str):
        raise TypeError(f"parse_design_text expects str, got {type(text).__name__}")
    raw = text.encode("utf-8", errors="surrogatepass")
    if len(raw) > MAX_FILE_BYTES:
        raise DesignFileError(_too_big(len(raw)), path=path)
    try:
        raw.decode("utf-8")
    except UnicodeDecodeError:
        raise DesignFileError("text contains unpaired surrogate characters", path=path) from None
    return _build(text[1:] if text.startswith("\ufeff") else text, raw, path)


def parse_design_data(
    data: Mapping[str, TomlValue],
    path: str = "<data>",
    key_lines: Mapping[str, int] | None = None,
) -> Design:
    """Validate a design given as already parsed TOML data (same checks as :func:`load_design`).

    For programs that build designs as data, e.g. a sweep that overrides keys of a base design
    (:mod:`pamcert.sweep.points`): no TOML text is written and re-read.

    Parameters
    ----------
    data : mapping
        What :func:`tomllib.loads` returns for a design file.
    path : str
        Name used in messages and in ``Design.source.path``.
    key_lines : mapping, optional
        Line of each dotted key, e.g. those of the file ``data`` came from; default none.

    Returns
    -------
    Design
        ``source.sha256`` is that of the canonical JSON of ``data`` (sorted keys), a content
        hash: equal data, equal hash.

    Raises
    ------
    pamcert.errors.DesignFileError

    Examples
    --------
    >>> import tomllib
    >>> data = tomllib.loads(example_design_text())
    >>> data["sampling"]["T"] = "5 ms"
    >>> parse_design_data(data, path="point").T
    0.005
    """
    import json

    if not isinstance(data, Mapping):
        raise DesignFileError(f"expected a TOML table, got {type(data).__name__}", path=path)
    try:
        canon = json.dumps(data, sort_keys=True, separators=(",", ":"), default=str,
                           allow_nan=True)
    except (TypeError, ValueError, RecursionError) as exc:
        raise DesignFileError(f"design data cannot be hashed: {exc}", path=path) from None
    return _build_data(dict(data), dict(key_lines or {}), canon.encode("utf-8"), path)


def load_design(path: str | os.PathLike[str]) -> Design:
    """Load & validate stage: read a design file (schema 1) and return the typed Design.

    Parameters
    ----------
    path : str or os.PathLike
        A TOML file of at most :data:`MAX_FILE_BYTES` bytes.

    Returns
    -------
    Design
        SI units, angles in radians; ``source`` holds the path, the sha256 of the bytes, the
        line of every key and every value as written; ``warnings`` the suspicious values.

    Raises
    ------
    pamcert.errors.DesignFileError
        Missing, unreadable, a directory, too big, not UTF-8, TOML syntax (with line and
        column), or schema violations (every problem, each with its key path).
    """
    name = os.fspath(path)
    if isinstance(name, bytes):
        name = os.fsdecode(name)
    try:
        st = os.stat(name)
    except FileNotFoundError:
        raise DesignFileError("no such file", path=name) from None
    except OSError as exc:
        raise DesignFileError(f"cannot read: {exc.strerror or exc}", path=name) from None
    if stat.S_ISDIR(st.st_mode):
        raise DesignFileError("is a directory, expected a design file (TOML)", path=name)
    if st.st_size > MAX_FILE_BYTES:
        raise DesignFileError(_too_big(st.st_size), path=name)
    try:
        with open(name, "rb") as fh:
            raw = fh.read(MAX_FILE_BYTES + 1)
    except IsADirectoryError:
        raise DesignFileError("is a directory, expected a design file (TOML)", path=name) from None
    except OSError as exc:
        raise DesignFileError(f"cannot read: {exc.strerror or exc}", path=name) from None
    if len(raw) > MAX_FILE_BYTES:
        raise DesignFileError(_too_big(len(raw)) + " or more", path=name)
    return _build(_decode(raw, name), raw, name)


def parse_design(text: str, name: str = "<string>") -> Design:
    """Validate a design given as TOML text: :func:`parse_design_text` with ``path=name``.

    Parameters
    ----------
    text : str
        The TOML document.
    name : str
        Name used in messages and in ``Design.source.path``, e.g. the file it came from.

    Returns
    -------
    Design

    Raises
    ------
    pamcert.errors.DesignFileError
    """
    return parse_design_text(text, path=name)


def __getattr__(name: str) -> str:
    # EXAMPLE_DESIGN: the example's text (pamcert.design.example), for the importers that
    # still take it from here
    if name == "EXAMPLE_DESIGN":
        return example_design_text()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
