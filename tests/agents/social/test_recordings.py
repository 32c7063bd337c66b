"""ETH/UCY and THOR-Magni loaders on small fixture files."""

from pathlib import Path

import numpy as np
import pytest

from socnav_agents.social.recordings import (
    RecordingError,
    load_eth_ucy,
    load_scene,
    load_thor_magni,
    recording_files,
    resample_segment,
)
from socnav_envs.replay.recording import read_recording

DATA = Path(__file__).parent / "data"


def test_resample_segment_interpolates_inside_span_only():
    times = np.array([0.1, 0.5, 0.9])
    positions = np.array([[0.0, 0.0], [0.4, 0.8], [0.8, 0.8]])
    start, out = resample_segment(times, positions, 0.25)
    assert start == 1  # first grid time 0.25 >= 0.1; last 0.75 <= 0.9
    np.testing.assert_allclose(out, [[0.15, 0.3], [0.4, 0.8], [0.65, 0.8]])


def test_eth_ucy_fixture():
    scene = load_eth_ucy(DATA / "eth_small.txt")
    assert scene.name == "eth_small"
    assert scene.n_skipped_short == 1  # pedestrian 3: 5 annotations (1.6 s)
    ids = [t.person_id for t in scene.tracks]
    assert ids == ["1", "2", "4#0", "4#1"]  # pedestrian 4 is split at its missing annotation
    first = scene.tracks[0]
    # 14 annotations 0.4 s apart = 5.2 s -> grid points 0 .. 5.0 s = 21 points
    assert first.start_step == 0 and len(first.positions) == 21
    # At t = 0.4 s (grid step 1.6 -> not on grid); check t = 2.0 s = annotation 5.
    raw_x = 1.2 * 0.4 * 5 + 0.05 * np.sin(5 * 0.9)
    assert first.positions[8, 0] == pytest.approx(round(raw_x, 3), abs=1e-9)
    second_piece = scene.tracks[3]
    assert second_piece.start_step == round(13 * 0.4 / 0.25)  # annotation 13 at 5.2 s


def test_eth_ucy_frame_step_found_from_data(tmp_path):
    # Same walk annotated with frame step 6 instead of 10: same track.
    lines = [f"{6 * k}\t1\t{0.5 * k}\t0.0" for k in range(12)]
    (tmp_path / "step6.txt").write_text("\n".join(lines) + "\n")
    scene = load_eth_ucy(tmp_path / "step6.txt")
    np.testing.assert_allclose(np.diff(scene.tracks[0].positions[:, 0]), 0.5 * 0.25 / 0.4)


@pytest.mark.parametrize(
    "name, message",
    [
        ("eth_bad_columns.txt", r"eth_bad_columns.txt, line 2: expected 4 columns"),
        ("eth_non_numeric.txt", r"eth_non_numeric.txt, line 2: column 'x_m' is not a number"),
        ("eth_too_short.txt", "too short"),
        ("missing.txt", "not found"),
    ],
)
def test_eth_ucy_bad_files(name, message):
    with pytest.raises(RecordingError, match=message):
        load_eth_ucy(DATA / name)


def test_thor_magni_fixture():
    scene = load_thor_magni(DATA / "thor_small.csv")
    assert [t.person_id for t in scene.tracks] == ["Helmet_1", "Helmet_2#1"]
    assert scene.n_skipped_short == 1  # Helmet_2 before its 0.8 s gap; DARKO_Robot not a helmet
    h1 = scene.tracks[0]
    assert len(h1.positions) == 25  # 6 s at 0.25 s
    # millimetres -> metres: x = -2 + 1 t
    np.testing.assert_allclose(h1.positions[:, 0], -2.0 + 0.25 * np.arange(25), atol=1e-9)
    h2 = scene.tracks[1]
    assert h2.start_step == 6  # 1.3 s -> first grid point 1.5 s
    t = (h2.start_step + np.arange(len(h2.positions))) * 0.25
    # Marker mean = the helmet centre, also while only marker 2 is tracked (3.0 - 3.1 s).
    np.testing.assert_allclose(h2.positions[:, 0], 3.0 - 0.9 * t, atol=0.06)
    np.testing.assert_allclose(h2.positions[:, 1], -1.0 + 0.3 * t, atol=1e-9)


@pytest.mark.parametrize(
    "text, message",
    [
        ("FILE_ID,x\nTime,Helmet_1 X\n0,1\n", "'Frame'"),
        ("Frame,Time,Robot X,Robot Y\n0,0,1,1\n", "no position columns"),
        ("Frame,Time,Helmet_1 X,Helmet_1 Y\n0,0,1\n", "3 columns, the header has 4"),
        ("Frame,Time,Helmet_1 X,Helmet_1 Y\n0,0,1,oops\n", "non-numeric value 'oops'"),
    ],
)
def test_thor_magni_errors(tmp_path, text, message):
    bad = tmp_path / "bad.csv"
    bad.write_text(text)
    with pytest.raises(RecordingError, match=message):
        load_thor_magni(bad)


def test_load_scene_dispatch_and_directory(tmp_path):
    assert load_scene(DATA / "thor_small.csv").name == "thor_small"
    with pytest.raises(RecordingError, match="unknown recording type"):
        load_scene(DATA.parent / "test_recordings.py")
    with pytest.raises(RecordingError, match="no recordings"):
        recording_files(tmp_path)
    assert DATA / "eth_small.txt" in recording_files(DATA)


@pytest.mark.parametrize(
    "rows, message",
    [
        # the strict reader's checks, each naming the file and the line
        (["10 1 0 0", "0 1 1 0"], r"bad.txt, line 2: frame 0 comes after frame 10"),
        (["0 1 0 0", "0 1 1 0"], r"bad.txt, line 2: pedestrian 1 appears twice in frame 0"),
        (["0 1.5 0 0", "10 1 1 0"], r"bad.txt, line 1: column 'pedestrian_id' must be a whole"),
        (["0 1 0 0", "10 1 1 0", "25 1 2 0"], r"bad.txt, line 3: frame 25 is not on the common"),
        (["0 1 0 nan", "10 1 1 0"], r"bad.txt, line 1: column 'y_m' must be finite"),
    ],
)
def test_eth_ucy_is_read_by_the_envs_reader(tmp_path, rows, message):
    (tmp_path / "bad.txt").write_text("\n".join(rows) + "\n")
    with pytest.raises(RecordingError, match=message):
        load_eth_ucy(tmp_path / "bad.txt")
    with pytest.raises(RecordingError, match=message):  # the same error from the env side
        read_recording(tmp_path / "bad.txt")


def test_eth_ucy_tracks_equal_the_replay_tracks_where_nothing_is_split():
    # Pedestrians 1 and 2 of the fixture have no gap: the social loader's track and the replay's
    # track (the same reader and resampling) are the same numbers.
    scene = load_eth_ucy(DATA / "eth_small.txt")
    replay = {t.pedestrian_id: t for t in read_recording(DATA / "eth_small.txt").tracks(0.25)}
    for track in scene.tracks[:2]:
        other = replay[int(track.person_id)]
        assert track.start_step == other.first_step
        np.testing.assert_array_equal(track.positions, other.positions)
