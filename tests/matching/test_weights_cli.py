"""Weights round trip and one-line errors; ``marvo match`` npz outputs; training writes checkpoints,
every loss term in its log, resumes, and exports loadable weights."""
import csv
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from marvo.cli import main
from marvo.errors import MarvoError
from marvo.matching import get_matcher
from marvo.matching.para_loftr import PARALoFTR
from marvo.matching.presets import build_config
from marvo.matching.weights import export_checkpoint, export_model, load_model


def test_export_load_round_trip(tmp_path):
    torch.manual_seed(0)
    net = PARALoFTR(build_config("tiny", "marvo", image_size=(96, 72))).eval()
    path = export_model(net, tmp_path / "m.pt", {"steps": 3})
    back = load_model(path)
    # weights are stored in fp16: the loaded model holds exactly the fp16-rounded originals
    theirs = back.state_dict()
    for k, v in net.state_dict().items():
        expect = v.half().float() if v.is_floating_point() else v
        assert torch.equal(theirs[k], expect), k
    assert back.conf == net.conf and not back.training
    assert (tmp_path / "m.json").is_file()


def test_working_size_is_recorded_and_used_without_touching_the_weights(tmp_path):
    import json
    import subprocess
    import sys

    from marvo.matching.learned import LearnedMatcher
    from marvo.matching.weights import load_meta, set_working_size

    torch.manual_seed(0)
    path = export_model(PARALoFTR(build_config("tiny", "marvo", image_size=(96, 72))).eval(), tmp_path / "m.pt", {"steps": 3})
    before = load_model(path).state_dict()
    assert LearnedMatcher(load_model(path)).size == (96, 72)  # the training size
    r = subprocess.run([sys.executable, "-m", "marvo.commands.weights", str(path), "--working-size", "192x144"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert load_meta(path) == {"steps": 3, "working_size": [192, 144]}
    assert json.loads((tmp_path / "m.json").read_text())["meta"]["working_size"] == [192, 144]
    back = load_model(path)
    assert all(torch.equal(v, back.state_dict()[k]) for k, v in before.items())
    assert LearnedMatcher(back).size == (192, 144) and back.conf["image_size"] == (96, 72)
    assert LearnedMatcher(back, resolution=(64, 48)).size == (64, 48)  # an explicit size still wins
    out = LearnedMatcher(back).match(np.zeros((240, 320, 3), np.uint8) + 1, np.zeros((240, 320, 3), np.uint8))
    assert len(out["keypoints0"]) == 0
    set_working_size(path, None)
    assert "working_size" not in load_meta(path)
    with pytest.raises(MarvoError, match="multiples of 8"):
        set_working_size(path, (100, 75))
    with pytest.raises(MarvoError, match="missing"):
        set_working_size(tmp_path / "none.pt", (64, 48))
    lightning = {"pytorch-lightning_version": "2", "hyper_parameters": {"model_conf": back.conf},
                 "state_dict": {f"model.{k}": v for k, v in back.state_dict().items()}}
    torch.save(lightning, tmp_path / "last.ckpt")
    with pytest.raises(MarvoError, match="export it first"):
        set_working_size(tmp_path / "last.ckpt", (64, 48))
    r = subprocess.run([sys.executable, "-m", "marvo.commands.weights", str(path), "--working-size", "big"],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "WxH" in r.stderr and "Traceback" not in r.stderr


def test_missing_corrupt_and_incompatible_weights_raise_one_line_errors(tmp_path):
    with pytest.raises(MarvoError, match="missing"):
        load_model(tmp_path / "none.pt")
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(MarvoError, match="cannot read"):
        load_model(tmp_path / "bad.pt")
    net = PARALoFTR(build_config("tiny", "marvo"))
    path = export_model(net, tmp_path / "m.pt", {})
    ckpt = torch.load(path, weights_only=False)
    ckpt["conf"] = build_config("small", "marvo")  # weights of one size, config of another
    torch.save(ckpt, tmp_path / "mismatch.pt")
    with pytest.raises(MarvoError, match="does not fit") as err:
        load_model(tmp_path / "mismatch.pt")
    assert "\n" not in str(err.value)
    with pytest.raises(MarvoError, match="no shipped weights|missing"):
        get_matcher("marvo", preset="nonexistent")


@pytest.fixture(scope="module")
def image_pair(tmp_path_factory):
    import skimage.data

    d = tmp_path_factory.mktemp("imgs")
    img = skimage.data.astronaut()[::2, ::2]
    H = np.array([[1.0, 0.03, 6.0], [0.01, 1.0, 3.0], [0, 0, 1.0]])
    cv2.imwrite(str(d / "a.png"), img[:, :, ::-1])
    cv2.imwrite(str(d / "b.png"), cv2.warpPerspective(img, H, (256, 256))[:, :, ::-1])
    cv2.imwrite(str(d / "black.png"), np.zeros((64, 64), np.uint8))
    return d


def test_match_cli_single_pair_and_viz(image_pair, tmp_path):
    out = tmp_path / "m.npz"
    rc = main(["match", str(image_pair / "a.png"), str(image_pair / "b.png"), "--out", str(out), "--matcher", "orb",
               "--viz", str(tmp_path / "m.png")])
    assert rc == 0
    z = np.load(out)
    assert set(z.files) == {"keypoints0", "keypoints1", "confidence"}
    assert z["keypoints0"].shape[1] == 2 and len(z["keypoints0"]) == len(z["confidence"]) > 50
    assert cv2.imread(str(tmp_path / "m.png")) is not None


def test_match_cli_pair_list(image_pair, tmp_path):
    lst = image_pair / "pairs.txt"
    lst.write_text("# two pairs\na.png b.png\n\nblack.png a.png\n")
    rc = main(["match", "--pairs", str(lst), "--out", str(tmp_path / "out"), "--matcher", "sift"])
    assert rc == 0
    first, second = np.load(tmp_path / "out" / "0.npz"), np.load(tmp_path / "out" / "1.npz")
    assert len(first["keypoints0"]) > 20 and len(second["keypoints0"]) == 0


def test_match_cli_pair_list_checks_every_image_first_and_clears_an_earlier_runs_outputs(image_pair, tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    for name in ("0.npz", "1.npz", "7.npz", "7.png", "notes.txt"):
        (out / name).write_text("from an earlier run")
    lst = image_pair / "pairs2.txt"
    lst.write_text("a.png b.png\nb.png missing.png\n")
    assert main(["match", "--pairs", str(lst), "--out", str(out), "--matcher", "sift"]) == 2
    err = capsys.readouterr().err
    assert "pairs2.txt:2:" in err and "missing.png is not a file" in err
    assert (out / "0.npz").read_text() == "from an earlier run"  # nothing was matched or removed
    lst.write_text("a.png b.png\n")
    assert main(["match", "--pairs", str(lst), "--out", str(out), "--matcher", "sift"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["0.npz", "notes.txt"]
    assert len(np.load(out / "0.npz")["keypoints0"]) > 20


def test_match_cli_bad_input_exits_2(image_pair, tmp_path, capsys):
    assert main(["match", str(image_pair / "nope.png"), str(image_pair / "a.png"), "--out", str(tmp_path / "x.npz"),
                 "--matcher", "orb"]) == 2
    assert "no such image" in capsys.readouterr().err
    (tmp_path / "l.txt").write_text("only_one.png\n")
    assert main(["match", "--pairs", str(tmp_path / "l.txt"), "--out", str(tmp_path / "o"), "--matcher", "orb"]) == 2
    assert main(["match", "--out", str(tmp_path / "o.npz"), "--matcher", "orb"]) == 2


def test_train_command_checkpoints_logs_resumes_and_exports(tmp_path, monkeypatch):
    import marvo.matching.train
    from marvo.matching.train import train_command

    # planar pairs only: a simulator render costs seconds, and the stream is tested elsewhere
    monkeypatch.setattr(marvo.matching.train, "SIM_PAIR_WEIGHT", 0.0)

    # the run folder is moved (copied from another machine, say) before it is resumed: Lightning then
    # versions the checkpoint as last-v1.ckpt unless told not to, and a second resume restarts from step 2
    monkeypatch.chdir(tmp_path)
    out = Path("run")
    assert train_command(model="marvo", preset="tiny", out="run0", steps=2, seed=1) == 0
    Path("run0").rename(out)
    assert (out / "checkpoints" / "last.ckpt").is_file()
    rows = list(csv.DictReader(open(out / "training_log.csv")))
    logged = {k for r in rows for k, v in r.items() if v}
    assert {"train/coarse", "train/fine", "train/photo", "train/phys", "train/total"} <= logged
    assert train_command(model="marvo", preset="tiny", out=str(out), steps=3, resume=True, seed=1) == 0
    ckpt = torch.load(out / "checkpoints" / "last.ckpt", weights_only=False)
    assert ckpt["global_step"] == 3
    steps = [int(r["step"]) for r in csv.DictReader(open(out / "training_log.csv")) if r.get("train/total")]
    assert steps == [0, 1, 2]  # the log of the first run survives the resume
    from marvo.matching.train import RESUME_SEED_STRIDE
    from marvo.matching.weights import load_meta

    # the resumed part draws new pairs instead of replaying the first part's
    assert load_meta(out / "marvo-tiny.pt")["stream_seed"] == 1 + RESUME_SEED_STRIDE
    # a second resume continues from the first resume's state: last.ckpt is overwritten, no last-v1.ckpt
    assert train_command(model="marvo", preset="tiny", out=str(out), steps=4, resume=True, seed=1) == 0
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == ["last.ckpt"]
    assert torch.load(out / "checkpoints" / "last.ckpt", weights_only=False)["global_step"] == 4
    assert load_meta(out / "marvo-tiny.pt")["stream_seed"] == 1 + 2 * RESUME_SEED_STRIDE
    # tiny trains 2 pairs a step: its batch norms keep their running averages at run time
    assert load_meta(out / "marvo-tiny.pt")["bn_statistics"] == "running"
    steps = [int(r["step"]) for r in csv.DictReader(open(out / "training_log.csv")) if r.get("train/total")]
    assert steps == [0, 1, 2, 3]
    model = load_model(out / "marvo-tiny.pt")
    assert model.para is not None
    path = export_checkpoint(out / "checkpoints" / "last.ckpt", tmp_path / "exp.pt")
    assert load_model(path).num_parameters() == model.num_parameters()
    # fine-tuning from the exported model: the frozen part of the CNN stays put, the rest moves
    ft = tmp_path / "ft"
    assert train_command(model="marvo", preset="tiny", out=str(ft), steps=2, stage="finetune",
                         init=str(out / "marvo-tiny.pt"), seed=2) == 0
    tuned = load_model(ft / "marvo-tiny.pt").state_dict()
    start = model.state_dict()
    assert torch.equal(tuned["backbone.layer1.0.conv1.weight"], start["backbone.layer1.0.conv1.weight"])
    assert not torch.equal(tuned["backbone.layer3.0.conv1.weight"], start["backbone.layer3.0.conv1.weight"])
    with pytest.raises(MarvoError, match="--init"):
        train_command(model="marvo", preset="tiny", out=str(tmp_path / "ft2"), steps=1, stage="finetune")
    # the adapter stage: PARA moves, every other layer stays the init's
    ad = tmp_path / "para"
    assert train_command(model="marvo", preset="tiny", out=str(ad), steps=2, stage="para",
                         init=str(out / "marvo-tiny.pt"), seed=3, physical_fields=True) == 0
    assert load_meta(ad / "marvo-tiny.pt")["train_conf"]["physical_fields"] is True
    # a resume without the flag keeps it: the run's fields go on learning from the physics alone
    assert train_command(model="marvo", preset="tiny", out=str(ad), steps=3, stage="para", resume=True, seed=3) == 0
    assert load_meta(ad / "marvo-tiny.pt")["train_conf"]["physical_fields"] is True
    with pytest.raises(MarvoError, match="loftr has no PARA"):
        train_command(model="loftr", preset="tiny", out=str(tmp_path / "p3"), steps=1, physical_fields=True)
    adapted = load_model(ad / "marvo-tiny.pt").state_dict()
    moved = {k for k in start if not torch.equal(adapted[k].float(), start[k].float())}
    assert moved and all(k.startswith("para.") for k in moved if not k.endswith(("running_mean", "running_var", "num_batches_tracked")))
    assert any(k.startswith("para.") and k.endswith("weight") for k in moved)
    with pytest.raises(MarvoError, match="loftr has none"):
        train_command(model="loftr", preset="tiny", out=str(tmp_path / "p2"), steps=1, stage="para", init=str(out / "marvo-tiny.pt"))
    with pytest.raises(MarvoError, match="nothing to resume"):
        train_command(model="loftr", preset="tiny", out=str(tmp_path / "fresh"), steps=1, resume=True)
    with pytest.raises(MarvoError, match="held-out"):
        train_command(model="loftr", preset="tiny", out=str(tmp_path / "x"), steps=1, seed=10**7)


def test_weights_from_before_the_absolute_field_inputs_load_as_they_were_trained(tmp_path):
    """A PARA config without ``field_inputs`` (weights written before the heads saw the image's absolute
    intensities) loads without those layers and predicts what it did; an ``--init`` from it starts the new
    layers at zero, so the model starts as the old one."""
    from marvo.matching.train import init_heads

    torch.manual_seed(0)
    conf = build_config("tiny", "marvo")
    conf["para"] = {k: v for k, v in conf["para"].items() if k != "field_inputs"}
    conf["para"]["field_inputs"] = "normalised"
    old = PARALoFTR(conf).eval()
    path = export_model(old, tmp_path / "old.pt", {"steps": 1})
    blob = torch.load(path, weights_only=False)
    del blob["conf"]["para"]["field_inputs"]
    torch.save(blob, path)
    loaded = load_model(path)
    assert loaded.para.conf["field_inputs"] == "normalised" and not hasattr(loaded.para, "cell_fields")
    new = PARALoFTR(build_config("tiny", "marvo")).eval()
    assert new.para.conf["field_inputs"] == "absolute"
    assert init_heads(new, loaded) == []
    images = torch.rand(2, 3, 120, 160)
    with torch.no_grad():
        a, b = loaded.encode(images)["para"], new.encode(images)["para"]
    for k in ("beta", "B_inf", "z", "gamma"):
        assert torch.allclose(a[k], b[k], atol=1e-6), k


def test_batch_statistics_ignore_the_running_averages(tmp_path):
    from marvo.matching.learned import LearnedMatcher
    from marvo.matching.weights import set_working_size

    torch.manual_seed(0)
    net = PARALoFTR(build_config("tiny", "marvo", image_size=(96, 72))).eval()
    path = export_model(net, tmp_path / "m.pt", {"steps": 1})
    rng = np.random.default_rng(0)
    img0 = (rng.random((72, 96, 3)) * 255).astype(np.uint8)
    img1 = np.roll(img0, 3, axis=1)

    def run(model, **kw):
        return LearnedMatcher(model, threshold=0.0, **kw).model({"image0": torch.from_numpy(img0).permute(2, 0, 1)[None] / 255.0,
                                                                  "image1": torch.from_numpy(img1).permute(2, 0, 1)[None] / 255.0})["conf_matrix"]

    wrecked = load_model(path)
    for m in wrecked.modules():  # running averages that match nothing (a batch-1 run's last few pairs, say)
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.add_(3.0)
            m.running_var.mul_(20.0)
    assert not torch.allclose(run(load_model(path)), run(wrecked))  # eval mode uses them...
    assert torch.allclose(run(load_model(path), bn_statistics="batch"), run(wrecked, bn_statistics="batch"), atol=1e-5)
    # ...unless the weights say "batch": then LearnedMatcher normalises with the pair's own statistics
    set_working_size(path, None, bn_statistics="batch")
    assert all(m.running_mean is None for m in LearnedMatcher(load_model(path)).model.modules()
               if isinstance(m, torch.nn.BatchNorm2d))
    assert all(m.running_mean is not None for m in LearnedMatcher(load_model(path), bn_statistics="running").model.modules()
               if isinstance(m, torch.nn.BatchNorm2d))
    with pytest.raises(MarvoError, match="batch or running"):
        set_working_size(path, None, bn_statistics="median")


def test_training_state_resumes_a_run_elsewhere_and_continues_its_log(tmp_path, monkeypatch):
    """The compact state a run writes (fp16 weights, bfloat16 optimiser moments, the log inside) resumes it in
    an empty folder, as on a fresh machine: the step count, the pair stream, the optimiser and the merged log
    (with the fine-tuning's starting weights' log first) all go on; bad files give one-line errors."""
    import marvo.matching.train
    from marvo.matching.train import RESUME_SEED_STRIDE, train_command
    from marvo.matching.weights import load_meta

    monkeypatch.setattr(marvo.matching.train, "SIM_PAIR_WEIGHT", 0.0)
    monkeypatch.chdir(tmp_path)
    assert train_command(model="marvo", preset="tiny", out="pre", steps=2, seed=3) == 0
    assert train_command(model="marvo", preset="tiny", out="a", steps=3, seed=4, stage="finetune", init="pre/marvo-tiny.pt") == 0
    state = Path("a/marvo-tiny.state.pt")
    full = torch.load("a/checkpoints/last.ckpt", weights_only=False)
    assert state.stat().st_size < 0.6 * Path("a/checkpoints/last.ckpt").stat().st_size
    rows = list(csv.DictReader(open("a/training_log.csv")))
    assert [(r["stage"], int(r["step"])) for r in rows if r.get("train/total")] == \
        [("pretrain", 0), ("pretrain", 1), ("finetune", 0), ("finetune", 1), ("finetune", 2)]
    # elsewhere: only the state file
    moved = tmp_path / "elsewhere" / "s.pt"
    moved.parent.mkdir()
    state.rename(moved)
    assert train_command(model="marvo", preset="tiny", out="b", steps=5, resume_from=str(moved)) == 0
    ckpt = torch.load("b/checkpoints/last.ckpt", weights_only=False)
    assert ckpt["global_step"] == 5
    meta = load_meta("b/marvo-tiny.pt")
    assert meta["stage"] == "finetune" and meta["seed"] == 4 and meta["stream_seed"] == 4 + RESUME_SEED_STRIDE
    assert meta["init"]["file"] == "marvo-tiny.pt" and meta["init"]["steps"] == 2
    rows = list(csv.DictReader(open("b/training_log.csv")))
    assert [(r["stage"], int(r["step"])) for r in rows if r.get("train/total")] == \
        [("pretrain", 0), ("pretrain", 1)] + [("finetune", i) for i in range(5)]
    # the optimiser went on from its moments (not a fresh Adam): the first moments were carried over
    opt_a = full["optimizer_states"][0]["state"]
    opt_b = ckpt["optimizer_states"][0]["state"]
    assert set(opt_a) == set(opt_b) and int(opt_b[0]["step"]) == 5
    with pytest.raises(MarvoError, match="already holds a run"):
        train_command(model="marvo", preset="tiny", out="b", steps=6, resume_from=str(moved))
    with pytest.raises(MarvoError, match="--model marvo --preset tiny"):
        train_command(model="loftr", preset="tiny", out="c", steps=6, resume_from=str(moved))
    cut = tmp_path / "cut.pt"
    cut.write_bytes(moved.read_bytes()[:1000])
    with pytest.raises(MarvoError, match="truncated or corrupt"):
        train_command(model="marvo", preset="tiny", out="d", steps=6, resume_from=str(cut))
    with pytest.raises(MarvoError, match="no such training state"):
        train_command(model="marvo", preset="tiny", out="e", steps=6, resume_from="nope.pt")
