"""evaluate records, films and replays: a recorded operator scores exactly as the live one."""

import numpy as np
import pytest

pytest.importorskip("minari")

from baselines.experiments.evaluate import evaluate  # noqa: E402

KW = dict(alpha=0.05, duration=1.5, engage_time=1.0, target="random")


def test_recorded_operator_scores_as_the_live_one(tmp_path):
    live = evaluate("pd", seeds=[4, 9], record=tmp_path / "rec", **KW)
    again = evaluate(f"recording:{tmp_path / 'rec'}", **KW)  # its own seeds
    assert again["seeds"] == [4, 9]
    assert again["returns"] == live["returns"]  # bit for bit
    for a, b in zip(live["per_episode"], again["per_episode"]):
        assert a["effort_l2"] == b["effort_l2"] and a["final_distance"] == b["final_distance"]
    zero = evaluate("zero", seeds=[4, 9], **KW)
    assert zero["returns"] != live["returns"], "the replay must act, not idle"


def test_recorded_operator_refuses_other_settings_and_seeds(tmp_path):
    evaluate("pd", seeds=[2], record=tmp_path / "rec", **KW)
    with pytest.raises(ValueError, match="settings"):
        evaluate(f"recording:{tmp_path / 'rec'}", **{**KW, "alpha": 1.0})
    with pytest.raises(ValueError, match="seed"):
        evaluate(f"recording:{tmp_path / 'rec'}", seeds=[3], **KW)
    with pytest.raises(ValueError, match="record"):
        evaluate(f"recording:{tmp_path / 'rec'}", record=tmp_path / "again", **KW)


def test_video_has_one_file_per_episode_with_the_rgb_frames(tmp_path):
    imageio = pytest.importorskip("imageio.v3")
    evaluate("proportional", seeds=[1, 2], video=tmp_path / "vid", **{**KW, "duration": 0.5})
    files = sorted((tmp_path / "vid").glob("*.mp4"))
    assert [f.name for f in files] == ["proportional_seed1.mp4", "proportional_seed2.mp4"]
    frames = imageio.imread(files[0], index=None)
    assert frames.ndim == 4 and frames.shape[0] >= 10 and frames.shape[-1] == 3
    assert np.ptp(frames[-1].astype(int)) > 50, "a frame of the view, not a blank"


def test_cli_record_into_a_relative_directory(tmp_path, monkeypatch, capsys):
    """``evaluate --operator pd --record rec1`` as typed: the recording lands in ./rec1 and
    replays from there; a second run into it is refused without blaming a trained operator."""
    from consensus_env.cli import main
    from consensus_env.recording import load_recording, replay

    monkeypatch.chdir(tmp_path)
    argv = ["evaluate", "--operator", "pd", "--alpha", "0.05", "--episodes", "2", "--duration", "0.5"]
    assert main([*argv, "--no-progress", "--record", "rec1"]) == 0
    capsys.readouterr()
    assert load_recording(tmp_path / "rec1").seeds == [0, 1]
    assert replay("rec1", check=True).ok
    assert main([*argv, "--no-progress", "--record", "rec1"]) == 2
    err = capsys.readouterr().err
    assert "already holds a recording" in err and "trained" not in err


def test_against_labels_a_model_file_apart_from_the_shipped_operator(tmp_path, capsys):
    """``--model FILE --against trained``: the paired block reads ``<file stem> - trained (<shipped
    file's stem>)``."""
    import shutil

    from baselines.policies.trained import MODELS_DIR, shipped_name
    from consensus_env.cli import main

    mine = tmp_path / "my_operator.json"
    shutil.copy(MODELS_DIR / shipped_name("cmaes", "dynamic", 0.05, None), mine)
    argv = ["evaluate", "--operator", "trained", "--model", str(mine), "--against", "trained"]
    assert main([*argv, "--alpha", "0.05", "--episodes", "2", "--duration", "0.5", "--no-progress"]) in (0, 1)
    out = capsys.readouterr().out
    shipped = shipped_name("cmaes", "dynamic", 0.05, None).removesuffix(".json")
    assert f"(my_operator - trained ({shipped}), per seed)" in out and "trained - trained" not in out
    assert "operator my_operator on the dynamic controller" in out
    assert f"operator trained ({shipped}) on the dynamic controller" in out
