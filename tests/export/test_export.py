"""Exports of a run folder: TRC, C3D, BVH, JSON, CSV; their reloads, the filter and the CLI."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from torchtrack import load_keypoints, to_eval_joints
from torchtrack.body import DOF_NAMES, JOINT_NAMES, BodyModel
from torchtrack.experiments.mocap.bvh import parse_bvh, read_bvh
from torchtrack.export import FORMATS, export_run, load_run_motion, parse_filter, parse_formats
from torchtrack.export.__main__ import main
from torchtrack.export.bvh import euler_zxy_degrees
from torchtrack.export.filter import FilterConfig, fill_gaps, lowpass

from made_runs import make_run

LOST = (5, 6, 20)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    clean, poses, joints, shape, cams = make_run(out, lost=LOST)
    return out, poses.numpy(), joints.numpy(), shape


@pytest.fixture(scope="module")
def exported(run):
    out = run[0]
    return export_run(out), out / "export"


def tracked(n):
    ok = np.ones(n, bool)
    ok[list(LOST)] = False
    return ok


# ---------------------------------------------------------------------------- the run
def test_run_motion_reads_timing_and_shape(run):
    out, poses, joints, shape = run
    m = load_run_motion(out)
    assert m.fps == 50.0 and m.source_fps == 50.0 and m.frame_numbers == tuple(range(10, 40))
    assert torch.allclose(m.shape.lengths, shape.lengths, atol=1e-9)            # 12 decimals
    assert torch.allclose(m.shape.limbs, shape.limbs, atol=1e-9)
    assert m.lost.nonzero().flatten().tolist() == list(LOST)
    assert np.allclose(m.times, np.arange(10, 40) / 50.0)


def test_all_formats_written(exported):
    written, folder = exported
    assert set(written) == set(FORMATS) and all(p.exists() for p in written.values())
    assert len(list((folder / "keypoints3d").glob("*.json"))) == 30


# ---------------------------------------------------------------------------- TRC / C3D
def test_trc_header_is_opensims(exported):
    lines = (exported[1] / "motion.trc").read_text().splitlines()
    assert lines[0].split("\t")[:3] == ["PathFileType", "4", "(X/Y/Z)"]
    header = dict(zip(lines[1].split("\t"), lines[2].split("\t")))
    assert header == {"DataRate": "50", "CameraRate": "50", "NumFrames": "30", "NumMarkers": "15",
                      "Units": "m", "OrigDataRate": "50", "OrigDataStartFrame": "10", "OrigNumFrames": "30"}
    assert [n for n in lines[3].split("\t")[2:] if n] == list(JOINT_NAMES)
    assert lines[4].split("\t")[2:5] == ["X1", "Y1", "Z1"] and len(lines[4].split("\t")) == 2 + 45
    first = lines[5].split("\t")
    assert first[:2] == ["10", repr(10 / 50.0)] and len(first) == 47
    lost = lines[5 + LOST[0]].split("\t")
    assert lost[0] == str(10 + LOST[0]) and set(lost[2:]) == {""}            # missing: empty cells


@pytest.mark.parametrize("fmt, tol", [("trc", 1e-9), ("c3d", 0.1)])
@pytest.mark.parametrize("up", ["y", "z"])
def test_trc_and_c3d_reload_to_the_run_joints(run, tmp_path, fmt, tol, up):
    out, poses, joints, _ = run
    path = export_run(out, [fmt], tmp_path, up=up)[fmt]
    kp = load_keypoints(path, up=up if fmt == "trc" else None)   # C3D tells its axes itself
    assert kp.fps == 50.0 and kp.frame_numbers == tuple(range(10, 40))
    back, defined = to_eval_joints(kp)
    ok = tracked(len(joints))
    assert bool(defined.all()) and bool(back[~ok].isnan().all())
    assert np.abs(back.numpy()[ok] - joints[ok]).max() < tol


def test_y_up_puts_height_in_the_second_column(run, tmp_path):
    out, _, joints, _ = run
    row = (export_run(out, ["trc"], tmp_path)["trc"]).read_text().splitlines()[5].split("\t")
    head = [float(v) * 1000 for v in row[2 + 3 * 2: 2 + 3 * 3]]              # head_top
    assert head == pytest.approx([joints[0, 2, 1], joints[0, 2, 2], joints[0, 2, 0]])


# ---------------------------------------------------------------------------- BVH
def test_bvh_hierarchy_names_and_end_sites(exported):
    data = parse_bvh((exported[1] / "motion.bvh").read_text())
    joints = [n for n, c in zip(data.names, data.channels) if c]
    assert sorted(joints) == sorted(JOINT_NAMES) and data.names[0] == "pelvis"
    ends = {data.names[p] for n, p in zip(data.names, data.parents) if n.endswith("_end")}
    assert ends == {"l_ankle", "r_ankle", "l_wrist", "r_wrist", "head_top"}
    assert all(len(c) in (3, 6) for n, c in zip(data.names, data.channels) if not n.endswith("_end"))
    assert data.frame_time == pytest.approx(1 / 50.0) and data.values.shape[0] == 30


@pytest.mark.parametrize("up", ["y", "z"])
def test_bvh_reloads_through_our_reader(run, tmp_path, up):
    out, poses, joints, _ = run
    path = export_run(out, ["bvh"], tmp_path, up=up)["bvh"]
    motion = read_bvh(path, units="mm", up_axis=up)
    back = motion.joints.numpy()
    ok = tracked(len(joints))
    assert np.abs(back[ok] - joints[ok]).max() < 1.0
    assert np.abs(back[LOST[0]] - joints[LOST[0] - 1]).max() < 1.0          # lost: pose held
    assert motion.fps == 50.0


def test_bvh_reloads_through_bvhio(run, exported):
    bvhio = pytest.importorskip("bvhio")
    joints = run[2]
    root = bvhio.readAsHierarchy(str(exported[1] / "motion.bvh"))
    layout = root.layout()
    yup_from_zup = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])
    for t in np.flatnonzero(tracked(len(joints))):
        root.loadPose(int(t))
        pos = {joint.Name: np.array(joint.PositionWorld) for joint, _, _ in layout}
        got = np.stack([pos[n] for n in JOINT_NAMES])
        assert np.abs(got - joints[t] @ yup_from_zup.T).max() < 1.0, t


def test_euler_zxy_degrees_inverts_the_frameworks_rotation():
    from torchtrack.body.skeleton import euler_zxy

    g = torch.Generator().manual_seed(0)
    ang = (torch.rand(200, 3, generator=g, dtype=torch.float64) - 0.5) * torch.tensor([6.0, 3.0, 6.0])
    R = euler_zxy(ang[:, 0], ang[:, 1], ang[:, 2]).numpy()
    z, x, y = np.radians(euler_zxy_degrees(R)).T
    again = euler_zxy(torch.from_numpy(x), torch.from_numpy(y), torch.from_numpy(z)).numpy()
    assert np.abs(again - R).max() < 1e-12
    lock = euler_zxy(*torch.tensor([[np.pi / 2], [0.4], [0.3]], dtype=torch.float64)).numpy()
    z, x, y = np.radians(euler_zxy_degrees(lock)).T
    assert np.abs(euler_zxy(torch.from_numpy(x), torch.from_numpy(y), torch.from_numpy(z)).numpy() - lock).max() < 1e-12


# ---------------------------------------------------------------------------- JSON / CSV
def test_motion_json_schema(run, exported):
    _, poses, joints, shape = run
    doc = json.loads((exported[1] / "motion.json").read_text())
    assert doc["format"] == "torchtrack.motion" and doc["version"] == 1
    assert doc["dof_names"] == list(DOF_NAMES) and doc["joint_names"] == list(JOINT_NAMES)
    assert doc["units"] == "mm" and doc["up"] == "z" and doc["fps"] == 50.0 and doc["filter"] is None
    assert np.allclose(doc["body_shape"]["lengths"], shape.lengths.tolist())
    frames = doc["frames"]
    assert [f["frame"] for f in frames] == list(range(10, 40))
    assert [f["lost"] for f in frames] == [i in LOST for i in range(30)] and not any(f["filled"] for f in frames)
    assert frames[LOST[0]]["pose"] is None and frames[LOST[0]]["joints_mm"][0] == [None] * 3
    assert np.allclose(frames[0]["pose"], poses[0]) and np.allclose(frames[3]["joints_mm"], joints[3])
    again = load_keypoints(exported[1] / "motion.json")
    assert again.frame_numbers == tuple(range(10, 40)) and again.fps == 50.0


def test_easymocap_keypoints3d(run, exported):
    joints = run[2]
    folder = exported[1] / "keypoints3d"
    frame = json.loads((folder / "000010.json").read_text())
    assert len(frame) == 1 and frame[0]["id"] == 0 and np.array(frame[0]["keypoints3d"]).shape == (25, 4)
    assert json.loads((folder / f"{10 + LOST[0]:06d}.json").read_text()) == []
    kp = load_keypoints(folder, fps=50)                     # BODY_25 by its 25 keypoints
    back, defined = to_eval_joints(kp)
    assert kp.frame_numbers == tuple(range(10, 40)) and not defined[JOINT_NAMES.index("head_top")]
    limbs = [JOINT_NAMES.index(j) for j in ("l_knee", "r_ankle", "l_elbow", "r_wrist", "l_hip")]
    ok = tracked(len(joints))
    assert np.abs(back.numpy()[ok][:, limbs] - joints[ok][:, limbs]).max() < 1e-3       # 7 decimals of m


def test_csv(run, exported):
    joints = run[2]
    lines = (exported[1] / "motion.csv").read_text().splitlines()
    header = lines[0].split(",")
    assert header[:5] == ["frame", "time_s", "pelvis_x", "pelvis_y", "pelvis_z"]
    assert header[-2:] == ["lost", "filled"] and len(header) == 2 + 45 + 2 and len(lines) == 31
    row = lines[4].split(",")
    assert row[0] == "13" and np.allclose([float(v) for v in row[2:47]], joints[3].reshape(-1))
    lost = lines[1 + LOST[0]].split(",")
    assert lost[-2:] == ["1", "0"] and set(lost[2:47]) == {""}


# ---------------------------------------------------------------------------- filter
def test_filter_smooths_fills_short_gaps_and_keeps_long_ones(tmp_path):
    lost = (8, 9, 30, 31, 32, 33, 34, 35)               # a 2-frame gap and a 6-frame gap
    clean, poses, joints, shape, _ = make_run(tmp_path / "noisy", count=60, lost=lost, noise=0.03)
    truth = BodyModel(shape)(clean).joints.numpy()
    out = export_run(tmp_path / "noisy", ["csv", "json"], tmp_path / "f", filter="butterworth:6:4")
    doc = json.loads(out["json"].read_text())
    filled = [f["filled"] for f in doc["frames"]]
    assert [i for i, f in enumerate(filled) if f] == [8, 9]
    assert doc["frames"][32]["pose"] is None and doc["frames"][8]["lost"] and "butterworth" in doc["filter"]
    got = np.array([[[np.nan if v is None else v for v in j] for j in f["joints_mm"]] for f in doc["frames"]])
    ok = ~np.isnan(got).any(axis=(1, 2))
    assert ok.sum() == 60 - 6
    raw_ok = np.ones(60, bool)
    raw_ok[list(lost)] = False
    raw_err = np.linalg.norm(joints.numpy() - truth, axis=-1)[raw_ok].mean()
    filt_err = np.linalg.norm(got - truth, axis=-1)[raw_ok].mean()
    assert filt_err < 0.7 * raw_err                         # the noise is mostly above 6 Hz
    assert np.linalg.norm(got[8:10] - truth[8:10], axis=-1).mean() < 2 * raw_err
    bones = [(9, 10), (10, 11), (3, 4), (4, 5)]             # filtered poses keep bone lengths
    for a, b in bones:
        length = np.linalg.norm(got[ok][:, a] - got[ok][:, b], axis=-1)
        assert np.ptp(length) < 1e-6
    csv = out["csv"].read_text().splitlines()
    assert csv[1 + 8].split(",")[-2:] == ["1", "1"] and csv[1 + 32].split(",")[-2:] == ["1", "0"]


def test_filter_pieces():
    t = np.arange(100) / 50.0
    x = np.column_stack([np.sin(2 * np.pi * t), np.sin(2 * np.pi * 20 * t)])
    y = lowpass(x, 50.0, FilterConfig(6.0))
    assert np.abs(y[10:-10, 0] - x[10:-10, 0]).max() < 0.05      # 1 Hz passes (no phase lag)
    assert np.abs(y[10:-10, 1]).max() < 0.05                     # 20 Hz is gone
    gap = x.copy()
    gap[40:43] = np.nan
    gap[:2] = np.nan
    filled, flags = fill_gaps(gap, 3)
    assert flags.nonzero()[0].tolist() == [40, 41, 42] and np.isnan(filled[:2]).all()
    assert np.abs(filled[40:43, 0] - x[40:43, 0]).max() < 0.01
    with pytest.raises(ValueError, match="below half the frame rate"):
        lowpass(x, 10.0, FilterConfig(6.0))


@pytest.mark.parametrize("text", ["gauss:3", "butterworth", "butterworth:x", "butterworth:-1",
                                  "butterworth:6:2:1"])
def test_bad_filter(text):
    with pytest.raises(ValueError, match="--filter"):
        parse_filter(text)


# ---------------------------------------------------------------------------- rate, CLI
def test_stepped_run_numbers_and_times(tmp_path):
    make_run(tmp_path / "r", count=10, fps=25.0, start=4, step=2)
    path = export_run(tmp_path / "r", ["trc"])["trc"]
    lines = path.read_text().splitlines()
    assert lines[2].split("\t")[:3] == ["25", "25", "10"]
    rows = [ln.split("\t") for ln in lines[5:]]
    assert [int(r[0]) for r in rows] == list(range(4, 24, 2))
    assert [float(r[1]) for r in rows] == pytest.approx(np.arange(4, 24, 2) / 50.0)
    assert load_keypoints(path).frame_numbers == tuple(range(4, 24, 2))


def test_cli(run, tmp_path, capsys):
    assert main([str(run[0]), "--format", "trc,csv", "--out", str(tmp_path / "o"), "--up", "z"]) == 0
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == ["motion.csv", "motion.trc"]
    assert "trc:" in capsys.readouterr().out
    assert main([str(run[0]), "--format", "fbx"]) == 2
    assert "error: --format" in capsys.readouterr().err
    assert main([str(tmp_path / "none")]) == 1
    assert "error: no run folder" in capsys.readouterr().err
    assert main([str(run[0]), "--filter", "butterworth:40", "--out", str(tmp_path / "p")]) == 1
    assert "below half the frame rate" in capsys.readouterr().err


def test_parse_formats():
    assert parse_formats("trc, BVH,trc") == ("trc", "bvh") and parse_formats(None) == tuple(FORMATS)
    with pytest.raises(ValueError, match="unknown"):
        parse_formats("trc,obj")


def test_frames_never_seen(tmp_path):
    _, poses, joints, _, _ = make_run(tmp_path / "r", count=8, unseen=2)
    out = export_run(tmp_path / "r", ["bvh", "csv", "trc"])
    bvh = read_bvh(out["bvh"], units="mm").joints.numpy()
    assert np.abs(bvh[:3] - joints[2].numpy()).max() < 1.0          # held from the first seen pose
    assert np.abs(bvh[2:] - joints[2:].numpy()).max() < 1.0
    rows = out["csv"].read_text().splitlines()[1:]
    assert [r.split(",")[-2] for r in rows] == ["1", "1"] + ["0"] * 6
    kp = load_keypoints(out["trc"])
    assert kp.positions[:2].isnan().all() and not kp.positions[2:].isnan().any()


def test_a_run_folder_is_a_keypoint_source(run):
    out, _, joints, _ = run
    kp = load_keypoints(out)
    assert kp.names == JOINT_NAMES and kp.fps == 50.0 and kp.frame_numbers == tuple(range(10, 40))
    assert np.array_equal(kp.positions.numpy(), joints)
