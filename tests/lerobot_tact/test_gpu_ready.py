"""The paper presets' training device (cuda where the trainer sees a GPU, AMP off) and `fetch-weights`."""

from __future__ import annotations

import dataclasses

import pytest

from lerobot_tact.cli import main
from lerobot_tact.errors import TactError
from lerobot_tact.study import PRESETS, Study


def _device_args(preset, tmp_path):
    args = Study(preset, tmp_path).train_args("tact", [0, 1], 1000)
    return [a for a in args if a.startswith(("--policy.device", "--policy.use_amp"))]


@pytest.mark.parametrize("name", ["paper", "lift_paper"])
def test_paper_presets_train_on_cuda_when_the_trainer_sees_a_gpu_with_amp_off(name, tmp_path, monkeypatch):
    import torch

    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    assert _device_args(PRESETS[name], tmp_path) == ["--policy.device=cuda", "--policy.use_amp=false"]
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert _device_args(PRESETS[name], tmp_path) == ["--policy.device=cpu", "--policy.use_amp=false"]


def test_cpu_presets_leave_the_device_to_lerobot_and_a_bad_device_is_refused(tmp_path, monkeypatch):
    import torch

    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    for name in ("quick", "quick_data", "lift_quick", "bag_quick"):
        assert PRESETS[name].device is None and _device_args(PRESETS[name], tmp_path) == []
    assert (
        _device_args(dataclasses.replace(PRESETS["quick"], device="cpu"), tmp_path)[0]
        == "--policy.device=cpu"
    )
    with pytest.raises(TactError, match=r"device 'gpu' is not allowed; valid: None, 'auto', 'cpu', 'cuda'"):
        dataclasses.replace(PRESETS["paper"], device="gpu")


def _hub(monkeypatch, tmp_path):
    """TORCH_HOME in a temporary folder, and a download that fails as it does without network."""
    import urllib.error

    import torch

    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))

    def no_network(url, **kw):
        raise urllib.error.URLError("[Errno -2] Name or service not known")

    monkeypatch.setattr(torch.hub, "load_state_dict_from_url", no_network)
    return tmp_path / "torch" / "hub" / "checkpoints" / "resnet18-f37072fd.pth"


def test_fetch_weights_offline_says_where_to_copy_the_file(tmp_path, monkeypatch, capsys):
    dest = _hub(monkeypatch, tmp_path)
    assert main(["fetch-weights"]) == 2
    err = capsys.readouterr().err
    assert "could not be downloaded from https://download.pytorch.org/models/resnet18-f37072fd.pth" in err
    assert f"copy resnet18-f37072fd.pth to {dest}" in err and "TORCH_HOME" in err
    assert not dest.exists()


def test_fetch_weights_reports_a_file_already_in_the_cache_without_network(tmp_path, monkeypatch, capsys):
    dest = _hub(monkeypatch, tmp_path)
    dest.parent.mkdir(parents=True)
    dest.write_bytes(b"x" * 2_000_000)
    assert main(["fetch-weights"]) == 0
    assert capsys.readouterr().out.strip() == (
        f"ResNet18_Weights.IMAGENET1K_V1: already present at {dest} (2.0 MB)"
    )


def test_fetch_weights_prints_where_a_download_went(tmp_path, monkeypatch, capsys):
    import torch

    dest = _hub(monkeypatch, tmp_path)

    def fake_download(url, **kw):  # what torch.hub does: the file into <hub>/checkpoints/
        dest.parent.mkdir(parents=True, exist_ok=True)
        dest.write_bytes(b"y" * 1_000_000)

    monkeypatch.setattr(torch.hub, "load_state_dict_from_url", fake_download)
    assert main(["fetch-weights"]) == 0
    assert (
        f"downloaded from https://download.pytorch.org/models/resnet18-f37072fd.pth to {dest} (1.0 MB)"
        in (capsys.readouterr().out)
    )
