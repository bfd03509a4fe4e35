"""Bad motion capture: BVH and DeepMimic files and ``--motion`` specs given to
``python -m torchtrack.synth`` and the readers. A clear error naming the file and line (or
frame), exit code 1 for a file, 2 for a spec no reader takes."""
from __future__ import annotations

import json
import math

import pytest

from torchtrack import synth
from torchtrack.experiments.mocap import load_motion, parse_bvh, read_bvh

from .conftest import assert_clear_error, cli

HIERARCHY = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Chest
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 5 0
    }
  }
}
MOTION
"""
ROW = "0 90 0 0 0 0 1 2 3"          # 9 channels


def _bvh(tmp_path, motion: str, name="m.bvh"):
    path = tmp_path / name
    path.write_text(HIERARCHY + motion)
    return path


def test_good_bvh_reads(tmp_path):
    data = parse_bvh(HIERARCHY + f"Frames: 3\nFrame Time: 0.01\n{ROW}\n{ROW}\n{ROW}\n")
    assert data.values.shape == (3, 9)


def test_short_frame_line_is_named_not_shifted(tmp_path):
    path = _bvh(tmp_path, f"Frames: 3\nFrame Time: 0.01\n{ROW}\n0 90 0 0 0 0 1 2\n{ROW} {ROW}\n")
    with pytest.raises(ValueError, match=r"m\.bvh: BVH line 20 \(frame 1\): expected 9 values.*got 8"):
        read_bvh(path, units="cm")


def test_long_frame_line_is_named(tmp_path):
    path = _bvh(tmp_path, f"Frames: 2\nFrame Time: 0.01\n{ROW} 7\n{ROW}\n")
    with pytest.raises(ValueError, match=r"BVH line 19 \(frame 0\).*got 10"):
        read_bvh(path, units="cm")


@pytest.mark.parametrize("header,words", [
    ("Frames: -2\nFrame Time: 0.01\n", "at least one frame"),
    ("Frames: 0\nFrame Time: 0.01\n", "at least one frame"),
    ("Frames: two\nFrame Time: 0.01\n", "Frames: <count>"),
    ("Frames: 2\nFrame Time: 0\n", "positive number of seconds"),
    ("Frames: 2\nFrame Time: nan\n", "positive number of seconds"),
    ("Frames: 2\n", "incomplete"),
])
def test_bad_motion_header(tmp_path, header, words):
    path = _bvh(tmp_path, header + f"{ROW}\n{ROW}\n" if "Frame Time" in header else header)
    with pytest.raises(ValueError, match="m.bvh") as info:
        read_bvh(path, units="cm")
    assert words in str(info.value)


def test_frames_and_no_data(tmp_path):
    path = _bvh(tmp_path, "Frames: 5\nFrame Time: 0.01\n\n")
    with pytest.raises(ValueError, match=r"m\.bvh: BVH declares 5 frames but holds no frame data"):
        read_bvh(path, units="cm")


def test_non_number_and_nan_in_a_frame(tmp_path):
    path = _bvh(tmp_path, f"Frames: 2\nFrame Time: 0.01\n{ROW}\n0 90 0 0 x 0 1 2 3\n")
    with pytest.raises(ValueError, match=r"line 20 \(frame 1\): 'x' is not a number"):
        read_bvh(path, units="cm")
    path = _bvh(tmp_path, f"Frames: 2\nFrame Time: 0.01\n{ROW}\n0 90 0 0 nan 0 1 2 3\n")
    with pytest.raises(ValueError, match=r"line 20 \(frame 1\): non-finite"):
        read_bvh(path, units="cm")


def test_end_sites_named_in_order():
    joints = "".join(f"  End Site\n  {{\n    OFFSET {k} 1 0\n  }}\n" for k in range(4))
    text = ("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n  CHANNELS 3 Xposition Yposition Zposition\n"
            + joints + "}\nMOTION\nFrames: 1\nFrame Time: 0.01\n0 0 0\n")
    data = parse_bvh(text)
    assert data.names == ("Hips", "Hips_end", "Hips_end1", "Hips_end2", "Hips_end3")


def test_many_end_sites_parse_in_linear_time():
    """A hierarchy of 20 000 End Sites on one joint (naming each by a scan of the names so far
    is quadratic: minutes on such files): all named, none twice."""
    sites = "".join(f"End Site\n{{\nOFFSET {k} 1 0\n}}\n" for k in range(20000))
    text = ("HIERARCHY\nROOT Hips\n{\nOFFSET 0 0 0\nCHANNELS 3 Xposition Yposition Zposition\n" + sites
            + "}\nMOTION\nFrames: 1\nFrame Time: 0.01\n0 0 0\n")
    data = parse_bvh(text)
    assert len(data.names) == 20001 and len(set(data.names)) == 20001


def test_bvh_that_is_binary(tmp_path):
    path = tmp_path / "b.bvh"
    path.write_bytes(bytes(range(256)) * 8)
    with pytest.raises(ValueError, match=r"b\.bvh: not a text BVH file"):
        read_bvh(path)


def _deepmimic(tmp_path, frames, name="dm.txt"):
    path = tmp_path / name
    path.write_text(json.dumps({"Loop": "none", "Frames": frames}))
    return path


def _frame():
    f = [1 / 60, 0.0, 0.9, 0.0, 1.0, 0.0, 0.0, 0.0]             # dt, root position, root quaternion
    for kind in ("s", "s", "s", "r", "s", "s", "r", "s", "r", "s", "s", "r"):   # humanoid3d joints
        f += [1.0, 0.0, 0.0, 0.0] if kind == "s" else [0.0]
    return f


def test_good_deepmimic_reads(tmp_path):
    motion = load_motion(_deepmimic(tmp_path, [_frame(), _frame()]))
    assert len(motion) == 2 and bool(motion.joints.isfinite().all())


@pytest.mark.parametrize("column,value,words", [(9, math.nan, "non-finite"), (2, math.inf, "non-finite")])
def test_deepmimic_non_finite_values(tmp_path, column, value, words):
    frames = [_frame(), _frame()]
    frames[1][column] = value
    path = tmp_path / "dm.txt"
    path.write_text(json.dumps({"Frames": frames}).replace("NaN", "NaN").replace("Infinity", "Infinity"))
    with pytest.raises(ValueError, match=rf"dm\.txt: frame 1: {words}.*column {column}"):
        load_motion(path)


def test_deepmimic_zero_quaternion(tmp_path):
    frames = [_frame(), _frame()]
    frames[0][8:12] = [0.0, 0.0, 0.0, 0.0]                       # the chest
    with pytest.raises(ValueError, match=r"frame 0: the chest quaternion .* norm 0"):
        load_motion(_deepmimic(tmp_path, frames))


def test_deepmimic_ragged_frames(tmp_path):
    frames = [_frame(), _frame()[:-3]]
    with pytest.raises(ValueError, match=r"dm\.txt: expected 'Frames' as a list of equal-length"):
        load_motion(_deepmimic(tmp_path, frames))


def test_deepmimic_not_json(tmp_path):
    path = tmp_path / "dm.txt"
    path.write_text("Frames: 1\n")
    with pytest.raises(ValueError, match=r"dm\.txt: not a DeepMimic motion \(not JSON"):
        load_motion(path)


def _synth(tmp_path, motion, *extra):
    return cli(synth.main, ["--motion", motion, "--out", tmp_path / "out", "--frames", "0:1", "--views", "1",
                            "--size", "32x24", "--background-frames", "0", "--quiet", *extra])


def test_synth_motion_that_is_a_folder(tmp_path):
    (tmp_path / "moves.bvh").mkdir()
    assert_clear_error(_synth(tmp_path, tmp_path / "moves.bvh"), 1, "moves.bvh", "folder")


def test_synth_unknown_builtin_is_a_usage_error(tmp_path):
    assert_clear_error(_synth(tmp_path, "builtin:moonwalk"), 2, "builtin:moonwalk", "builtin:walk")


def test_synth_short_bvh_line_names_file_and_line(tmp_path):
    path = _bvh(tmp_path, f"Frames: 2\nFrame Time: 0.01\n{ROW}\n0 90\n")
    assert_clear_error(_synth(tmp_path, path), 1, path, "line 20")


def test_synth_into_an_existing_sequence_names_overwrite(tiny_seq, tmp_path):
    outcome = cli(synth.main, ["--motion", "builtin:walk", "--out", tiny_seq, "--quiet"])
    assert_clear_error(outcome, 1, str(tiny_seq), "--overwrite")


def test_synth_out_is_a_file(tmp_path):
    (tmp_path / "out").write_text("x")
    assert_clear_error(_synth(tmp_path, "builtin:walk"), 1, tmp_path / "out", "is a file")
