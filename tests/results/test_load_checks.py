"""Nothing that comes back in is trusted (issue 44): a result cannot be changed after the fact, and
``load`` refuses a file whose arrays have the wrong shapes and demotes an ``optimal`` whose numbers do
not hold — random corruptions of a valid file included: none loads as optimal."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from scp_arm import InvalidParameterError, Status, load, preset, solve
from scp_arm.results.json_io import DEMOTED

_CACHE: dict[str, dict] = {}


def valid(name: str = "torque") -> dict:
    """A valid result file's content (the seed move at N = 20, one start; the accel QP)."""
    if name not in _CACHE:
        r = solve(preset(name, N=20), starts=1)
        assert r.status is Status.OPTIMAL
        _CACHE[name] = json.loads(r.to_json())
    return copy.deepcopy(_CACHE[name])


def _load(tmp_path, d: dict, name: str = "r.json"):
    path = tmp_path / name
    path.write_text(json.dumps(d), encoding="utf-8")
    return load(path)


def test_a_result_cannot_be_made_to_lie():
    r = solve(preset("torque", N=20), starts=1)
    for name in ("t", "x", "u"):
        arr = getattr(r, name)
        with pytest.raises(ValueError):
            arr[:] = 0.0
        with pytest.raises(ValueError):
            arr.flags.writeable = True
    given_u = np.ones((20, 2))
    from dataclasses import replace

    r2 = replace(r, u=given_u)
    given_u[:] = 5.0  # the caller's array is copied on the way in
    assert np.all(r2.u == 1.0)


@pytest.mark.parametrize("change,fragment", [
    (lambda d: d.update(x=[row[:3] for row in d["x"]]), "x = 'shape (21, 3)'"),
    (lambda d: d.update(u=d["u"][:-3]), "u = 'shape (17, 2)'"),
    (lambda d: d.update(t=d["t"][:-1]), "t = 'shape (20,)'"),
    (lambda d: d.update(x=[[1.0, 2.0], [3.0]]), "must be a result JSON"),
])
def test_load_refuses_arrays_of_the_wrong_shape(tmp_path, change, fragment):
    d = valid()
    change(d)
    with pytest.raises(InvalidParameterError) as err:
        _load(tmp_path, d)
    assert fragment in str(err.value)


@pytest.mark.parametrize("change,why", [
    (lambda d: d.update(objective=None), "objective"),
    (lambda d: d["x"][5].__setitem__(2, None), "NaN"),
    (lambda d: d.update(t=d["t"][::-1]), "times"),
    (lambda d: d.update(T=3.0, t=list(np.linspace(0, 3.0, 21))), "horizon T = 3 s is not its problem's T = 2 s"),
    (lambda d: d["u"][3].__setitem__(0, 1e308), "objective"),
    (lambda d: d.update(u=[[0.0, 0.0]] * 20, objective=0.0), "dynamics defect"),
    (lambda d: d.update(objective=d["objective"] * 0.5), "is not the one its controls give"),
])
def test_load_demotes_an_optimal_whose_numbers_do_not_hold(tmp_path, change, why):
    d = valid()
    change(d)
    r = _load(tmp_path, d)
    assert r.status is Status.SOLVER_ERROR and r.optimality == ""
    assert r.message.startswith(DEMOTED) and why in r.message, r.message


def test_track_refuses_a_demoted_result_in_one_line_and_ends_at_once(tmp_path, capsys):
    from scp_arm.cli import main

    d = valid()
    d["u"][3][0] = 1e308
    path = tmp_path / "absurd.json"
    path.write_text(json.dumps(d), encoding="utf-8")
    code = main(["track", str(path), "--trials", "0"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "must be optimal" in err[0]
    d = valid()
    d["x"] = [row[:3] for row in d["x"]]
    path.write_text(json.dumps(d), encoding="utf-8")
    code = main(["track", str(path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code in (2, 4) and len(err) == 1 and "shape" in err[0]


# ------------------------------------------------------------------ random corruptions
_REQUIRED = ("x", "u", "t", "objective", "T", "N", "status", "problem_definition", "message")


def _corrupt(d: dict, data: st.DataObject) -> dict:
    """One random corruption of a result file's content that changes what its claim rests on."""
    kind = data.draw(st.sampled_from(["drop", "reshape", "nan", "huge", "swap", "perturb", "grid"]))
    n = len(d["u"])
    if kind == "drop":
        del d[data.draw(st.sampled_from(_REQUIRED))]
    elif kind == "reshape":
        which = data.draw(st.sampled_from(["x", "u", "t"]))
        how = data.draw(st.sampled_from(["row", "column", "transpose"]))
        if how == "row":
            d[which] = d[which][:-1]
        elif how == "column" and which != "t":
            d[which] = [r[:-1] for r in d[which]]
        else:
            d[which] = np.asarray(d[which]).T.tolist() if which != "t" else d[which] + [d[which][-1] + 1.0]
    elif kind in ("nan", "huge"):
        which = data.draw(st.sampled_from(["x", "u", "t", "objective", "T"]))
        value = None if kind == "nan" else data.draw(st.sampled_from([1e308, -1e308, 1e30]))
        if which in ("objective", "T"):
            d[which] = value
        elif which == "t":
            d["t"][data.draw(st.integers(1, n))] = value
        else:
            rows = d[which]
            k = data.draw(st.integers(0, len(rows) - 1))
            rows[k][data.draw(st.integers(0, len(rows[k]) - 1))] = value
    elif kind == "swap":
        a, b = data.draw(st.sampled_from([("x", "u"), ("objective", "T"), ("t", "x"), ("u", "t")]))
        d[a], d[b] = d[b], d[a]
    elif kind == "perturb":
        which = data.draw(st.sampled_from(["x", "u", "objective"]))
        rel = data.draw(st.floats(1e-3, 10.0)) * data.draw(st.sampled_from([1.0, -1.0]))
        if which == "objective":
            d["objective"] *= 1.0 + rel
        else:
            rows = d[which]
            k = data.draw(st.integers(1 if which == "x" else 0, len(rows) - 2))
            rows[k][data.draw(st.integers(0, len(rows[k]) - 1))] += rel * (1.0 + abs(rows[k][0]))
    else:  # the grid: another N or T in the problem than the trajectory's
        key = data.draw(st.sampled_from(["N", "T"]))
        d["problem_definition"][key] = d["problem_definition"][key] * 2
    return d


@given(st.data())
def test_no_corruption_of_a_valid_result_loads_as_optimal(tmp_path_factory, data):
    d = _corrupt(valid(data.draw(st.sampled_from(["torque", "accel"]))), data)
    path = tmp_path_factory.mktemp("c") / "r.json"
    path.write_text(json.dumps(d), encoding="utf-8")
    try:
        r = load(path)
    except InvalidParameterError:
        return  # refused
    assert r.status is not Status.OPTIMAL, r.message
