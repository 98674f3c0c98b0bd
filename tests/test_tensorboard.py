"""What a short run writes to TensorBoard, read back from its event files."""

import io
import json
from pathlib import Path

import pytest
from PIL import Image
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from tensorboard.backend.event_processing.event_file_loader import RawEventFileLoader
from tensorboard.compat.proto import event_pb2
from tensorboard.plugins.hparams import plugin_data_pb2

import train

DEBUG = Path(__file__).parents[1] / "configs" / "debug.yaml"


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs")
    assert train.main(["--config", str(DEBUG), f"run_dir={out}", "trials=2", "video_every=2", "video_frames=10",
                       "progress=false"]) == 0
    (run_dir,) = out.iterdir()
    events = EventAccumulator(str(run_dir), size_guidance={"images": 0, "tensors": 0, "scalars": 0})
    events.Reload()
    return run_dir, events


def test_scalars_per_trial_member_and_elites(short_run):
    _, events = short_run
    scalars = set(events.Tags()["scalars"])
    expected = {"eval/return", "eval/steps", "time/plan_ms_per_step", "time/env_steps_per_s", "time/env_steps",
                "model/elite/train_nll", "model/elite/train_mse", "model/elite/holdout_nll",
                "model/elite/holdout_mse", "model/logvar/mean", "model/logvar/min", "model/logvar/max",
                "model/logvar/upper_bound_mean", "model/logvar/lower_bound_mean", "model_epoch/train_loss",
                "model_epoch/holdout_mse"}
    expected |= {f"model/member_{m}/{split}_{kind}" for m in range(2) for split in ("train", "holdout")
                 for kind in ("mse", "nll")}
    assert expected <= scalars, expected - scalars
    assert [e.step for e in events.Scalars("eval/return")] == [0, 1, 2]
    assert [e.step for e in events.Scalars("model/elite/holdout_nll")] == [1, 2]
    steps = [e.value for e in events.Scalars("eval/steps")]
    assert steps == [30, 30, 30]
    # The logged values are the ones in trials.jsonl.
    run_dir, _ = short_run
    rows = [json.loads(line) for line in (run_dir / "trials.jsonl").read_text().splitlines()]
    assert [e.value for e in events.Scalars("eval/return")] == pytest.approx([r["eval/return"] for r in rows])


def raw_summaries(run_dir: Path):
    """Every summary value in the run's event files, as written (the accumulator drops the
    hparams plugin's value-less summaries)."""
    for path in run_dir.glob("events.out.tfevents.*"):
        for record in RawEventFileLoader(str(path)).Load():
            yield from event_pb2.Event.FromString(record).summary.value


def test_config_as_text_and_as_hparams(short_run):
    run_dir, events = short_run
    tensors = events.Tags()["tensors"]
    assert "config/text_summary" in tensors
    text = events.Tensors("config/text_summary")[0].tensor_proto.string_val[0].decode()
    assert "planner:" in text and "horizon: 5" in text
    # planner.precision as resolved on this machine (float32 here: the config asks for it)
    assert events.Tensors("planner/dtype/text_summary")[0].tensor_proto.string_val[0].decode() == "float32"
    (value,) = [v for v in raw_summaries(run_dir) if v.tag == "_hparams_/session_start_info"]
    plugin = value.metadata.plugin_data.content
    start = plugin_data_pb2.HParamsPluginData.FromString(plugin).session_start_info
    assert start.hparams["planner.horizon"].number_value == 5
    assert start.hparams["model.type"].string_value == "PE"


def test_a_video_of_the_episode(offscreen_rendering, short_run):
    _, events = short_run
    assert events.Tags()["images"] == ["video/episode"]
    (video,) = events.Images("video/episode")
    assert video.step == 2  # video_every=2: trial 2 only
    gif = Image.open(io.BytesIO(video.encoded_image_string))
    assert gif.format == "GIF" and gif.size == (160, 120)
    assert gif.n_frames == 10  # 30 steps, at most 10 frames: every 3rd
    frames = []
    for index in (0, gif.n_frames - 1):
        gif.seek(index)
        frames.append(gif.convert("RGB"))
    assert frames[0].getextrema() != ((0, 0), (0, 0), (0, 0))  # something was drawn
    assert frames[0].tobytes() != frames[1].tobytes()  # and it moved


def test_a_run_without_working_rendering_warns_and_goes_on(tmp_path, monkeypatch):
    import pets.build
    import pets.rollout

    def broken(env):
        import warnings

        warnings.warn("off-screen rendering failed (test)", stacklevel=2)
        return None

    monkeypatch.setattr(pets.rollout, "try_render", broken)
    # A back end that loads but fails to render (the probe itself said yes).
    monkeypatch.setattr(pets.build, "choose_offscreen_backend", lambda gpu: ("osmesa", "test"))
    with pytest.warns(UserWarning, match="rendering failed"):
        assert train.main(["--config", str(DEBUG), f"run_dir={tmp_path}", "trials=2", "video_every=1",
                           "progress=false"]) == 0
    (run_dir,) = tmp_path.iterdir()
    events = EventAccumulator(str(run_dir))
    events.Reload()
    assert events.Tags()["images"] == [] and "eval/return" in events.Tags()["scalars"]
