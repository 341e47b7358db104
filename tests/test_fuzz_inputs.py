"""Property-based fuzzing of the input readers (Hypothesis, derandomized: the same examples every run).

Odometry lines, intrinsics files, ``world.json`` and scenario JSON are mutated from valid ones, and
depth queries are drawn in any dtype, rank and values (:mod:`dearllava.data.processor`); every
load must either succeed with sane numbers (finite poses, unit quaternions, positive focal lengths,
bounds inside the size limit, ...) or raise the package's own error
(:class:`dearllava.errors.DearLlavaError`), with a one-line message. Any other exception, or a
silently wrong number (NaN in a loaded pose), fails the test.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dearllava.data.iplanner_format import read_extrinsic, read_intrinsic_values, read_odometry
from dearllava.errors import DearLlavaError
from dearllava.eval.scenario import load_scenario
from dearllava.sim.worldio import MAX_EXTENT_M, load_world

FUZZ = settings(max_examples=60, derandomize=True, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow])


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    """One folder for the whole module (each example overwrites its file)."""
    return tmp_path_factory.mktemp("fuzz")


def _load_or_own_error(load, path):
    """``load(path)``; a DearLlavaError is an accepted outcome (returns None); its message is one line."""
    try:
        return load(path)
    except DearLlavaError as exc:
        assert "\n" not in str(exc), f"multi-line error: {exc}"
        assert len(str(exc)) < 1000, f"error message too long ({len(str(exc))} characters)"
        return None


# ------------------------------------------------------------------------------------------- numbers
NUMBER_TEXT = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(min_value=-10**400, max_value=10**400).map(str),
    st.sampled_from(["nan", "-inf", "inf", "1e999", "-0", "0x10", "1_0", "", "[", "]", "  ", "1e-320", "1e308"]),
    st.text(alphabet="0123456789.eE+-, []x\t", max_size=8),
)


def _mutated_line(draw, base: list[float]) -> str:
    tokens = [repr(v) for v in base]
    for _ in range(draw(st.integers(0, 3))):
        op = draw(st.sampled_from(["replace", "drop", "insert"]))
        k = draw(st.integers(0, max(len(tokens) - 1, 0)))
        if op == "replace" and tokens:
            tokens[k] = draw(NUMBER_TEXT)
        elif op == "drop" and tokens:
            tokens.pop(k)
        else:
            tokens.insert(k, draw(NUMBER_TEXT))
    sep = draw(st.sampled_from([", ", " ", ",", "\t"]))
    line = sep.join(tokens)
    return f"[{line}]" if draw(st.booleans()) else line


@st.composite
def odometry_files(draw) -> bytes:
    lines = []
    for k in range(draw(st.integers(1, 4))):
        base = [0.5 * k, 0.1 * k, 0.0, 0.0, 0.0, math.sin(0.1 * k), math.cos(0.1 * k)]
        lines.append(_mutated_line(draw, base) if draw(st.booleans()) else "[" + ", ".join(map(repr, base)) + "]")
    data = ("\n".join(lines) + "\n").encode("utf-8")
    if draw(st.integers(0, 9)) == 0:  # now and then: bytes that are not UTF-8
        data += draw(st.binary(min_size=1, max_size=6))
    return data


@FUZZ
@given(data=odometry_files())
def test_odometry_loads_finite_unit_poses_or_raises_own_error(work, data):
    path = work / "odom_ground_truth.txt"
    path.write_bytes(data)
    odom = _load_or_own_error(read_odometry, path)
    if odom is not None:
        assert odom.ndim == 2 and odom.shape[1] == 7 and len(odom) >= 1
        assert np.isfinite(odom).all(), odom
        np.testing.assert_allclose(np.linalg.norm(odom[:, 3:], axis=1), 1.0, atol=1e-9)
    ext = _load_or_own_error(read_extrinsic, path)  # the same line form: [qx, qy, qz, qw, tx, ty, tz]
    if ext is not None:
        assert np.isfinite(ext).all() and np.allclose(ext[:3, :3] @ ext[:3, :3].T, np.eye(3), atol=1e-9)


@st.composite
def intrinsics_files(draw) -> bytes:
    k4 = [205.0, 0.0, 320.5, 0.0, 0.0, 205.0, 180.5, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]
    base = draw(st.sampled_from([k4, [v for i, v in enumerate(k4) if i < 12], [205.0, 0.0, 320.5, 0.0, 205.0,
                                                                                 180.5, 0.0, 0.0, 1.0]]))
    data = (_mutated_line(draw, base) + "\n").encode("utf-8")
    if draw(st.integers(0, 9)) == 0:
        data = draw(st.binary(max_size=12)) + data
    return data


@FUZZ
@given(data=intrinsics_files())
def test_intrinsics_load_a_pinhole_k_or_raise_own_error(work, data):
    path = work / "depth_intrinsic.txt"
    path.write_bytes(data)
    K = _load_or_own_error(read_intrinsic_values, path)
    if K is not None:
        assert K.shape == (3, 3) and np.isfinite(K).all()
        assert K[0, 0] > 0 and K[1, 1] > 0
        np.testing.assert_allclose(K[2], [0.0, 0.0, 1.0], atol=1e-6)


# ---------------------------------------------------------------------------------------------- JSON
JSON_LEAF = st.one_of(
    st.none(), st.booleans(), st.integers(min_value=-10**30, max_value=10**30),
    st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([1e7, -1e8, 1e300, 10**400, 0.0, 3, "x", ""]),
    st.text(alphabet="abcxyz.:/ ", max_size=6),
)
JSON_VALUE = st.recursive(JSON_LEAF, lambda inner: st.lists(inner, max_size=4)
                          | st.dictionaries(st.sampled_from(["points", "speed", "a", "mesh"]), inner, max_size=3),
                          max_leaves=8)


def _paths(value, prefix=()):
    """Every (path, value) inside a nested JSON value."""
    yield prefix, value
    if isinstance(value, dict):
        for k, v in value.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from _paths(v, prefix + (i,))


@st.composite
def mutated(draw, spec: dict):
    """``spec`` with 1-3 of its entries (at any depth) replaced, deleted, or given a new sibling key."""
    spec = json.loads(json.dumps(spec))
    for _ in range(draw(st.integers(1, 3))):
        paths = [p for p, _ in _paths(spec) if p]
        path = draw(st.sampled_from(paths))
        parent = spec
        for key in path[:-1]:
            parent = parent[key]
        op = draw(st.sampled_from(["replace", "replace", "delete", "add"]))
        if op == "replace":
            parent[path[-1]] = draw(JSON_VALUE)
        elif op == "delete":
            del parent[path[-1]]
        elif isinstance(parent, dict):
            parent[draw(st.sampled_from(["id", "motion", "bounds", "meta", "class_names", "attributes"]))] = \
                draw(JSON_VALUE)
        else:
            parent.append(draw(JSON_VALUE))
    return spec


GOOD_WORLD = {
    "format": "dearllava-world/1", "name": "fuzz", "bounds": [[-3.0, -3.0], [3.0, 3.0]],
    "class_names": ["background", "floor", "box", "person"], "meta": {"seed": 1},
    "objects": [
        {"id": 2, "mesh": "box.ply", "class": "box", "description": "the red box", "color": [200, 40, 40],
         "attributes": {"color": "red"}},
        {"mesh": "box.ply", "class": "person", "color": "blue",
         "motion": {"points": [[0.0, 0.0], [1.0, 1.0]], "speed": 1.0, "phase_m": 0.0, "yaw0": 0.0}},
    ],
}


@pytest.fixture(scope="module")
def world_dir(work):
    import trimesh

    d = work / "world"
    d.mkdir()
    trimesh.creation.box((1.0, 1.0, 1.0)).apply_translation((1.0, 0.0, 0.5)).export(d / "box.ply")
    return d


@FUZZ
@given(spec=mutated(GOOD_WORLD))
def test_world_json_loads_sane_world_or_raises_own_error(world_dir, spec):
    (world_dir / "world.json").write_text(json.dumps(spec))
    world = _load_or_own_error(load_world, world_dir)
    if world is not None:
        b = world.bounds
        assert b.shape == (2, 2) and np.isfinite(b).all() and (b[1] > b[0]).all()
        assert ((b[1] - b[0]) <= MAX_EXTENT_M).all()
        ids = [e.id for e in world.entities]
        assert len(set(ids)) == len(ids) and all(isinstance(i, int) and 1 <= i < 2**31 for i in ids)
        for e in world.entities:
            assert np.isfinite(e.mesh.vertices).all()
            assert isinstance(e.attributes, dict) and len(e.color) == 3
            if e.motion is not None:
                assert np.isfinite(e.motion.points).all() and e.motion.points.shape[1] == 2
                assert all(math.isfinite(v) for v in (e.motion.speed, e.motion.phase_m, e.motion.yaw0))
                assert all(math.isfinite(v) for v in e.motion.pose_at(1.5))
        assert all(isinstance(c, str) for c in world.class_names)


GOOD_SCENARIO = {
    "format": "dearllava-scenario/1", "name": "fuzz", "world": "indoor:1000", "pedestrians": True,
    "meta": {"suite": "x"},
    "episodes": [{"start": [1.0, 2.0, 0.5], "goal": [5.0, 6.0, 0.0]}, {"start": [0, 0, 0], "goal": [1, 1, 0]}],
}


JSON_NUMBER = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**400, 10**400),
                        st.sampled_from([10**400, -10**400, 2**64, math.nan, math.inf, True, None, "1.0"]))


@st.composite
def scenario_numbers(draw):
    """A valid scenario whose episode poses are random JSON numbers (huge integers, NaN, inf, ...)."""
    spec = json.loads(json.dumps(GOOD_SCENARIO))
    for ep in spec["episodes"]:
        for key in ("start", "goal"):
            if draw(st.booleans()):
                ep[key] = draw(st.lists(JSON_NUMBER, min_size=2, max_size=4))
    return spec


@FUZZ
@given(spec=st.one_of(mutated(GOOD_SCENARIO), scenario_numbers()), raw=st.integers(0, 19))
def test_scenario_json_loads_finite_episodes_or_raises_own_error(work, spec, raw):
    path = work / "scenario.json"
    text = json.dumps(spec)
    path.write_bytes(text.encode("utf-8") if raw else text.encode("utf-8")[: len(text) // 2] + b"\xff\xfe")
    sc = _load_or_own_error(load_scenario, path)
    if sc is not None:
        assert sc.episodes and isinstance(sc.world, str) and isinstance(sc.name, str)
        for ep in sc.episodes:
            assert len(ep.start) == 3 and len(ep.goal) == 3
            assert all(isinstance(v, float) and math.isfinite(v) for v in (*ep.start, *ep.goal))


# ------------------------------------------------------------------------------------ depth queries
@st.composite
def depth_queries(draw):
    """A depth query as a caller might hand it over: any dtype, rank 0-4, any values."""
    from hypothesis.extra import numpy as hnp

    dtype = draw(st.sampled_from([np.float32, np.float64, np.float16, np.uint16, np.int32, np.bool_]))
    shape = draw(hnp.array_shapes(min_dims=0, max_dims=4, min_side=0, max_side=5))
    kind, bits = np.dtype(dtype).kind, 8 * np.dtype(dtype).itemsize
    elements = st.floats(allow_nan=True, allow_infinity=True, width=bits) if kind == "f" else None
    arr = draw(hnp.arrays(dtype, shape, elements=elements))
    return arr if draw(st.integers(0, 4)) else arr.tolist()


@FUZZ
@given(depth=depth_queries(), size=st.sampled_from([None, (3, 4), (7, 2)]),
       max_depth_m=st.sampled_from([0.5, 10.0]))
def test_depth_query_is_clean_or_raises_own_error(depth, size, max_depth_m):
    from dearllava.data.processor import Processor, ProcessorConfig

    proc = Processor(ProcessorConfig(max_depth_m=max_depth_m, image_size=size))
    out = _load_or_own_error(proc.depth, depth)
    if out is not None:
        assert out.dtype == torch.float32 and out.dim() in (3, 4) and out.shape[-3] == 1
        if size is not None:
            assert tuple(out.shape[-2:]) == size
        assert bool(torch.isfinite(out).all()) and float(out.min()) >= 0.0
        assert float(out.max()) <= max_depth_m * (1 + 1e-5)
