"""``scp_arm.load``: a result read back from its JSON is the result that wrote it (issue 34's
round trip, and the input of ``scp-arm track``)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from scp_arm import InvalidParameterError, Status, load, preset, solve


@pytest.mark.parametrize(("name", "kwargs"), [("torque", dict(N=20)), ("accel", {}), ("time", {}),
                                              ("ee-pose", {})])
def test_load_round_trips_what_to_json_wrote(tmp_path, name, kwargs):
    r = solve(preset(name, **kwargs), starts=None if name == "torque" else 1)
    path = tmp_path / "r.json"
    path.write_text(r.to_json())
    back = load(path)
    assert back.to_json() == r.to_json()
    assert back.problem == r.problem and back.status is r.status
    assert np.array_equal(back.x, r.x, equal_nan=True) and np.array_equal(back.u, r.u, equal_nan=True)
    assert back.objective == r.objective or (np.isnan(back.objective) and np.isnan(r.objective))
    assert back.local_optima == r.local_optima and back.starts == r.starts and back.branches == r.branches


def test_a_loaded_result_samples_and_tracks_as_the_original(tmp_path):
    r = solve(preset("torque", N=20), starts=1)
    path = tmp_path / "r.json"
    path.write_text(r.to_json())
    back = load(path)
    t = np.linspace(0.0, r.T, 7)
    assert np.array_equal(back.sample(t), r.sample(t))
    assert np.array_equal(back.tracking().K, r.tracking().K)


def test_an_infeasible_result_round_trips_with_its_proof(tmp_path):
    r = solve(preset("ee-pose"))
    assert r.status is Status.INFEASIBLE
    path = tmp_path / "r.json"
    path.write_text(r.to_json())
    assert load(path).infeasibility == r.infeasibility


@pytest.mark.parametrize(("text", "match"), [
    ("not json", "is not a result JSON"), ("[1, 2]", "schema_version"),
    (json.dumps({"schema_version": 1, "status": "optimal"}), "must be a result JSON"),
    (json.dumps({"schema_version": 99}), "schema_version = 99"),
])
def test_what_is_not_a_result_is_refused(tmp_path, text, match):
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(InvalidParameterError, match=match):
        load(path)
