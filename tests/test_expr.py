"""The safe expression evaluator (pamcert.design.expr): whitelist, evaluation, robustness."""

from __future__ import annotations

import ast
import builtins
import math
import pickle

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pamcert.design.expr import parse_expression
from pamcert.errors import DesignFileError


@pytest.mark.parametrize(
    ("text", "token"),
    [
        ("__import__('os')", "__import__"),
        ("__import__('os').system('true')", "system"),
        ("os.system", "os.system"),
        ("t.real", "t.real"),
        ("(lambda: 1)()", "lambda"),
        ("lambda t: t", "lambda"),
        ("[x for x in (1, 2)]", "comprehensions"),
        ("sum(x for x in (1, 2))", "sum"),
        ("{x: 1 for x in (1,)}", "comprehensions"),
        ("x + 1", "'x'"),
        ("eval('1')", "eval"),
        ("open('/etc/passwd')", "open"),
        ("t[0]", "subscripts"),
        ("'abc'", "'abc'"),
        ("1 if t else 2", "conditional"),
        ("t < 1", "comparisons"),
        ("t and theta", "boolean"),
        ("sin(t, t)", "exactly one argument"),
        ("sin(x=t)", "keyword"),
        ("sin", "must be called"),
        ("(y := 1)", "assignments"),
        ("True", "True"),
        ("1j", "1j"),
        ("t // 2", "operator"),
        ("t % 2", "operator"),
        ("~1", "operator"),
        ("", "empty"),
        ("sin(", "cannot parse"),
    ],
)
def test_rejects_everything_outside_the_whitelist(text, token):
    with pytest.raises(DesignFileError) as exc:
        parse_expression(text, path="d.toml", key="scenario.0.d")
    assert exc.value.key == "scenario.0.d"
    assert exc.value.path == "d.toml"
    assert token in exc.value.message


def test_restricted_variable_list():
    assert parse_expression("theta", allowed=("theta",))(theta=2.0) == 2.0
    with pytest.raises(DesignFileError, match="unknown name 't'"):
        parse_expression("t", allowed=("theta",))


@pytest.mark.parametrize(
    ("text", "t", "theta", "omega", "expected"),
    [
        ("2*sin(t/20)", 10.0, 0.0, 0.0, 2 * math.sin(0.5)),
        ("sin(theta/2)", 0.0, 0.3, 0.0, math.sin(0.15)),
        ("-omega**2 + 3*t - 1/4", 2.0, 0.0, 1.5, -2.25 + 6 - 0.25),
        ("exp(-t) * cos(pi*theta) + tanh(omega)", 1.0, 0.5, 0.2,
         math.exp(-1) * math.cos(math.pi * 0.5) + math.tanh(0.2)),
        ("sqrt(abs(theta)) * sign(theta) + log(t) + tan(omega)", 2.0, -0.25, 0.1,
         -0.5 + math.log(2.0) + math.tan(0.1)),
        ("2**-1 + +t", 1.0, 0.0, 0.0, 1.5),
        ("sign(0)", 0.0, 0.0, 0.0, 0.0),
        ("e", 0.0, 0.0, 0.0, math.e),
    ],
)
def test_evaluates_like_math(text, t, theta, omega, expected):
    e = parse_expression(text)
    assert e(t, theta, omega) == pytest.approx(expected, rel=1e-14, abs=1e-15)
    assert e.fn(t, theta, omega) == pytest.approx(expected, rel=1e-14, abs=1e-15)


def test_domain_errors_give_nonfinite_values_not_exceptions():
    assert math.isnan(parse_expression("log(-1)")())
    assert math.isnan(parse_expression("sqrt(theta)")(theta=-1.0))
    assert math.isnan(parse_expression("1/t")(t=0.0))
    assert math.isinf(parse_expression("10**10**10")())
    assert math.isnan(parse_expression("(-8)**(1/3)")())


def test_numbers_and_variables_used():
    e = parse_expression(3)
    assert e() == 3.0 and e.variables == () and not e.is_zero
    assert parse_expression("0").is_zero
    assert parse_expression("omega*t + theta").variables == ("t", "theta", "omega")
    with pytest.raises(DesignFileError):
        parse_expression(True)
    with pytest.raises(DesignFileError):
        parse_expression(float("inf"))
    with pytest.raises(DesignFileError):
        parse_expression(["sin(t)"])
    with pytest.raises(DesignFileError, match="too large"):
        parse_expression("1" * 400)
    with pytest.raises(DesignFileError, match="at most"):
        parse_expression("t+" * 300 + "t")


def test_pickle_round_trip_rebuilds_from_text():
    e = parse_expression("2*sin(t/20)")
    e2 = pickle.loads(pickle.dumps(e))
    assert e2 == e and e2.source == "2*sin(t/20)"
    assert e2(t=7.0) == e(t=7.0)


_ALPHABET = st.sampled_from(list("tetaomgpisncoxlqrb_.,:;()[]{}'\"+-*/%<>=!&|^~@ 0123456789")
                            + ["__import__", "lambda", "sin(", "os", "for", "in", "**", "\n"])


@settings(max_examples=300, deadline=None)
@given(st.lists(_ALPHABET, max_size=30).map("".join))
def test_random_token_strings_never_execute_and_only_raise_design_file_errors(text):
    """Executing text needs eval/exec or a code object from compile(): spy on all three."""
    calls = []
    real = {name: getattr(builtins, name) for name in ("eval", "exec", "compile")}

    def forbidden(name):
        def spy(*args, **kwargs):
            calls.append(name)
            raise AssertionError(f"{name} called")
        return spy

    def compile_spy(source, filename, mode, flags=0, *args, **kwargs):
        if not flags & ast.PyCF_ONLY_AST:  # only parsing to a syntax tree is allowed
            calls.append("compile")
        return real["compile"](source, filename, mode, flags, *args, **kwargs)

    builtins.eval, builtins.exec = forbidden("eval"), forbidden("exec")
    builtins.compile = compile_spy
    try:
        try:
            e = parse_expression(text)
        except DesignFileError:
            e = None
        v = None if e is None else e(0.3, 0.1, -0.2)
    finally:
        for name, fn in real.items():
            setattr(builtins, name, fn)
    assert calls == []
    assert v is None or isinstance(v, float)


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=60))
def test_arbitrary_unicode_never_crashes(text):
    try:
        e = parse_expression(text)
    except DesignFileError:
        return
    assert isinstance(e(1.0, 0.5, 0.25), float)


def test_integer_arguments_cannot_force_exact_big_integer_powers():
    # 10**10**10 as Python ints never finishes; the evaluator works in floats
    assert parse_expression("t**t**t")(10) == math.inf
    assert parse_expression("theta**omega")(0, 2, 3) == 8.0
    assert parse_expression("0**(-1)")() == math.inf


@pytest.mark.parametrize("text", ["𝐭", "ｔ + 1", "ｓｉｎ(t)", "π", "t·2"])
def test_non_ascii_look_alikes_are_rejected(text):
    # Python's parser folds "𝐭" and "ｔ" into "t" (NFKC); the whitelist is ASCII
    with pytest.raises(DesignFileError, match="is not allowed in expression") as exc:
        parse_expression(text, key="scenario.0.d")
    assert exc.value.key == "scenario.0.d"
