"""Heavy stress runs, outside the default test command: ``python -m pytest -m heavy``.

- 1,000 reader/writer races: a reader opening and decoding an asset while a writer swaps two
  versions of it never sees a mix (manifest of one version, colour or depth of the other);
- the manifest fuzzer and the camera-path / head-trace parsers at 10,000 cases each: only
  ``lfplay.Error`` escapes.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import synthetic

sys.path.insert(0, str(Path(__file__).resolve().parent))  # the fuzzers and the race live beside this file
import test_fuzz as fuzz  # noqa: E402
import test_safety as safety  # noqa: E402

from lfplay.asset.writer import AssetWriter
from lfplay.geometry.rig import load_rig

pytestmark = pytest.mark.heavy

N = 10_000
HEAVY = settings(max_examples=N, deadline=None, database=None,
                 suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow,
                                        HealthCheck.data_too_large, HealthCheck.filter_too_much])


def test_reader_never_sees_a_mix_in_1000_races(tmp_path):
    ok, failed = safety.race(tmp_path, 1000)
    print(f"\n1000 races: {ok} consistent reads, {failed} clean failures (asset deleted under the reader), 0 mixed")
    assert ok + failed == 1000 and ok > 0


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    """The small asset the manifest fuzzer mutates (as in test_fuzz)."""
    rig = load_rig(fuzz.RIG)
    out = tmp_path_factory.mktemp("fuzz") / "a.lf"
    with AssetWriter(out, rig.cameras, rig.surface, rig_spec=rig.spec, fps=10.0) as wr:
        wr.add_frame(*synthetic.capture(rig))
    return out


@HEAVY
@given(data=st.data())
def test_manifest_mutations_10000(good, tmp_path_factory, data):
    fuzz.test_manifest_mutations_raise_only_error.hypothesis.inner_test(good, tmp_path_factory, data)


@HEAVY
@given(doc=fuzz.json_values | st.fixed_dictionaries({"keyframes": st.lists(fuzz.keyframe, max_size=4)})
       | st.lists(fuzz.keyframe, max_size=4))
def test_camera_path_json_10000(doc):
    fuzz.test_camera_path_json_raises_only_error.hypothesis.inner_test(doc)


@HEAVY
@given(header=st.sampled_from(["t,x,y,z,qw,qx,qy,qz", "time,px,py,pz,qw,qx,qy,qz", "", "t,x,y", "a,b,c"]),
       rows=st.lists(st.lists(fuzz.csv_cell, min_size=0, max_size=9), max_size=5), raw=st.text(max_size=60))
def test_head_trace_csv_10000(header, rows, raw):
    fuzz.test_head_trace_csv_raises_only_error.hypothesis.inner_test(header, rows, raw)
