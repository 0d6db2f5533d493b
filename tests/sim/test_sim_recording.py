"""``marvo synth dive --compression h264``: the frames as a video recorder keeps them (x264 through PyAV)."""
import sys

import numpy as np
import pytest
import yaml

from marvo.errors import MarvoError

av = pytest.importorskip("av", reason="H.264 recording needs PyAV: pip install 'marvo[video]'")


def _frames(root):
    import cv2

    paths = sorted((root / "mav0" / "cam0" / "data").glob("*.png"))
    return [p.name for p in paths], [cv2.imread(str(p), cv2.IMREAD_COLOR).astype(float) for p in paths]


def test_an_h264_recorded_dive_keeps_every_frame_in_order_at_its_quality_with_its_fields_untouched(tmp_path):
    """Every frame comes back under its own timestamp, a lower quality loses more, the bitrate is recorded and
    the depth and water fields are those of the uncompressed render (the frames' order through the encoder's
    delay: the test below)."""
    from marvo.sim.dive import synth_dive

    kwargs = dict(seconds=2.5, seed=3, water="3C", resolution=(96, 72), rate=10.0, progress=False)
    synth_dive(tmp_path / "raw", **kwargs)
    for q in (30, 90):
        synth_dive(tmp_path / f"q{q}", compression="h264", quality=q, **kwargs)
    names, raw = _frames(tmp_path / "raw")
    assert len(names) == 26  # 0 to 2.5 s at 10 Hz
    psnr = {}
    for q in (30, 90):
        rec_names, rec = _frames(tmp_path / f"q{q}")
        assert rec_names == names
        mse = np.array([np.mean((a - b) ** 2) for a, b in zip(rec, raw)])
        psnr[q] = float(np.mean(10 * np.log10(255.0 ** 2 / mse)))
        info = yaml.safe_load((tmp_path / f"q{q}" / "dive.yaml").read_text())
        assert info["arguments"]["compression"] == "h264" and info["arguments"]["quality"] == q
        assert info["effects"]["recording"]["crf"] == round(0.51 * (100 - q))
        assert info["effects"]["recording"]["kbit_s"] > 0
    assert psnr[30] + 3.0 < psnr[90], psnr
    assert psnr[90] < 80  # lossy still: the frames went through the codec
    for a, b in zip(*(sorted((tmp_path / n / "mav0" / "water0" / "data").glob("*.npz")) for n in ("raw", "q30"))):
        with np.load(a) as fa, np.load(b) as fb:
            assert all(np.array_equal(fa[k], fb[k]) for k in fa.files)
    for sub in ("depth0", "water0"):
        assert ((tmp_path / "raw" / "mav0" / sub / "data.csv").read_text()
                == (tmp_path / "q30" / "mav0" / sub / "data.csv").read_text())


def test_the_recorder_returns_each_frame_with_its_payload_and_a_lower_quality_stream_is_smaller():
    """Through the encoder's delay (frames come out a dozen pushes later) each recorded frame is nearest to
    the frame it was pushed with, and the bitrate falls with the quality. (At quality 20, CRF 41, x264 lets
    the B and P frames repeat their references: a starved recorder's repeated frames, so no nearest-frame
    check there.)"""
    import cv2

    from marvo.sim.camera import Recorder

    rng = np.random.default_rng(0)
    scene = cv2.GaussianBlur(rng.integers(0, 256, (140, 240, 3)).astype(np.uint8), (0, 0), 1.5)
    views = [np.ascontiguousarray(scene[i:i + 96, 2 * i:2 * i + 160]) for i in range(24)]  # panning 2 px a frame
    rates = {}
    for q in (20, 60, 95):
        rec = Recorder("h264", q, 160, 96, 10.0)
        first = rec.push(views[0], 0)
        assert first == []  # video waits for the frames after it
        out = first + [r for i, v in enumerate(views[1:], 1) for r in rec.push(v, i)] + rec.close()
        assert [p for _, p in out] == list(range(len(views)))
        mse = np.array([[np.mean((a.astype(float) - b) ** 2) for b in views] for a, _ in out])
        if q >= 60:
            assert np.array_equal(mse.argmin(axis=1), np.arange(len(views)))
        rates[q] = rec.kbit_s
    assert rates[20] < rates[60] < rates[95], rates


def test_h264_recording_refuses_odd_sizes_and_a_missing_pyav(tmp_path, monkeypatch):
    from marvo.sim.dive import synth_dive

    kwargs = dict(seconds=0.2, seed=0, rate=5.0, progress=False, compression="h264")
    with pytest.raises(MarvoError, match="even width and height; use e.g. 96x72"):
        synth_dive(tmp_path / "odd", resolution=(97, 72), **kwargs)
    with pytest.raises(MarvoError, match="--quality 101"):
        synth_dive(tmp_path / "q", resolution=(96, 72), quality=101, **kwargs)
    monkeypatch.setitem(sys.modules, "av", None)  # import av now raises ImportError
    with pytest.raises(MarvoError, match=r"needs PyAV .*marvo\[video\]"):
        synth_dive(tmp_path / "noav", resolution=(96, 72), **kwargs)
    assert not (tmp_path / "noav").exists()
