"""lima.latent_cache: the tokenizer pretrained alone, frozen, standardized, and every view encoded once."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
import torch
from safetensors.torch import load_file, save_file

from lima.batching import collate
from lima.configuration_lima import preset
from lima.latent_cache import (
    LatentCache,
    LatentWindows,
    freeze,
    link_cache_file,
    pretrain_tokenizer,
    standardized_cache,
)
from lima.tokenizers import ConvAutoencoder
from lima.trainer import TrainConfig, load_model, train
from recorder.dataset import EpisodeDataset, WindowConfig


@pytest.fixture(scope="module")
def dataset(episodes_128):
    return EpisodeDataset(episodes_128, WindowConfig(chunk=32, future_offsets=(32,), image_size=128))


def _image(ds: EpisodeDataset, e: int, cam: str, t: int) -> torch.Tensor:
    return torch.from_numpy(ds.view(e, cam, t)).permute(2, 0, 1)[None].float() / 255.0


def test_pretraining_lowers_the_reconstruction_error(dataset):
    torch.manual_seed(0)
    tok = ConvAutoencoder(16)
    hist = pretrain_tokenizer(tok, dataset, steps=40, batch_size=8, lr=1e-3, seed=0)
    recon = [h["recon"] for h in hist]
    assert len(recon) == 40 and np.mean(recon[-5:]) < 0.5 * recon[0]
    # a spent wall-clock budget stops it after the step in flight
    assert len(pretrain_tokenizer(tok, dataset, steps=40, batch_size=2, deadline=time.monotonic())) == 1
    with pytest.raises(ValueError, match="steps >= 0"):
        pretrain_tokenizer(tok, dataset, steps=-1)


def test_the_cache_holds_what_the_frozen_tokenizer_encodes_standardized(dataset):
    torch.manual_seed(0)
    tok = ConvAutoencoder(16)
    freeze(tok)
    assert not any(p.requires_grad for p in tok.parameters())
    cache = standardized_cache(tok, dataset)
    n = sum(ep["n"] for ep in dataset.episodes)
    for cam in dataset.cameras:
        assert cache.latents[cam].shape == (n, 16, 16, 16) and cache.latents[cam].dtype == torch.float16
    # standardized: every channel has mean 0 and std 1 over the recorded views
    mean, std = cache.channel_stats()
    np.testing.assert_allclose(mean.numpy(), 0.0, atol=2e-3)
    np.testing.assert_allclose(std.numpy(), 1.0, atol=2e-3)
    # and the tokenizer now encodes a view to exactly what the cache holds (within float16)
    e, t = len(dataset.episodes) - 1, dataset.episodes[-1]["n"] - 1
    with torch.no_grad():
        z = tok.encode(_image(dataset, e, "head", t))[0]
    torch.testing.assert_close(cache.get("head", e, t).float(), z, atol=2e-2, rtol=2e-3)


def test_latent_windows_are_the_dataset_items_with_latents_for_views(dataset):
    torch.manual_seed(0)
    tok = ConvAutoencoder(16)
    freeze(tok)
    cache = standardized_cache(tok, dataset)
    windows = LatentWindows(dataset, cache)
    i = len(dataset) - 3  # near the end: the future view is clamped to the last frame
    item, ref = windows[i], dataset[i]
    for key in ("state", "action", "action_is_pad", "instruction", "episode", "t"):
        np.testing.assert_array_equal(item[key], ref[key])
    e = ref["episode"]
    last = dataset.episodes[e]["n"] - 1
    assert torch.equal(item["future_latents"]["left_wrist"][0], cache.get("left_wrist", e, last))
    batch = collate([windows[0], windows[i]], dataset)
    assert "images" not in batch and batch["latents"]["head"].shape == (2, 16, 16, 16)
    assert batch["future_latents"]["right_wrist"].dtype == torch.float32
    assert batch["action"].shape == (2, 32, 56)


def _tc(steps: int, **kw) -> TrainConfig:
    return TrainConfig(steps=steps, batch_size=2, warmup_steps=1, decay_steps=steps, num_workers=0,
                       log_every=1, checkpoint_every=100, **kw)  # fmt: skip


def _count_encodings(monkeypatch) -> list[int]:
    """From now on, every time the views are encoded (a LatentCache built) appends to the list."""
    encoded: list[int] = []
    init = LatentCache.__init__

    def spy(self, *a, **kw):
        encoded.append(1)
        init(self, *a, **kw)

    monkeypatch.setattr(LatentCache, "__init__", spy)
    return encoded


def test_training_keeps_the_pretrained_tokenizer_frozen_across_resume(episodes_128, tmp_path, monkeypatch):
    run = train(episodes_128, tmp_path / "run", "tiny", _tc(2, tokenizer_steps=3), progress=False)
    assert (run / "latent_cache.pt").is_file()
    encoded = _count_encodings(monkeypatch)
    state = json.loads((run / "checkpoints" / "last" / "state.json").read_text())
    assert state["tokenizer"]["frozen"] and state["tokenizer"]["pretrain_steps"] == 3
    assert len(json.loads((run / "tokenizer_history.json").read_text())) == 3
    before = load_file(str(run / "checkpoints" / "last" / "model.safetensors"))
    train(episodes_128, tmp_path / "run", "tiny", _tc(4, tokenizer_steps=3), resume=True, progress=False)
    after = load_file(str(run / "checkpoints" / "last" / "model.safetensors"))
    tok = [k for k in before if k.startswith("tokenizer.")]
    assert "tokenizer.latent_scale" in tok and not torch.all(before["tokenizer.latent_scale"] == 1)
    assert all(torch.equal(before[k], after[k]) for k in tok)
    assert not torch.equal(before["dreamer.final.linear.weight"], after["dreamer.final.linear.weight"])
    hist = json.loads((run / "history.json").read_text())
    assert [h["step"] for h in hist] == [1, 2, 3, 4] and all(h["recon"] == 0 for h in hist)
    assert not encoded  # the resume loaded the views encoded by the first run from the run folder
    with pytest.raises(ValueError, match="joint_tokenizer"):
        train(episodes_128, tmp_path / "run", "tiny", _tc(6, joint_tokenizer=True), resume=True,
              progress=False)  # fmt: skip


def test_joint_tokenizer_training_is_still_available(episodes_128, tmp_path):
    run = train(episodes_128, tmp_path / "joint", "tiny", _tc(2, joint_tokenizer=True), progress=False)
    hist = json.loads((run / "history.json").read_text())
    state = json.loads((run / "checkpoints" / "last" / "state.json").read_text())
    assert not state["tokenizer"]["frozen"] and all(h["recon"] > 0 for h in hist)


def test_a_run_saved_before_latent_standardization_loads_with_identity_stats(episodes_128, tmp_path):
    run = train(episodes_128, tmp_path / "old", "tiny", _tc(1, joint_tokenizer=True), progress=False)
    ckpt = run / "checkpoints" / "last"
    for name in ("model.safetensors", "ema.safetensors"):
        w = load_file(str(ckpt / name))
        del w["tokenizer.latent_shift"], w["tokenizer.latent_scale"]
        save_file(w, str(ckpt / name))
    model, _ = load_model(run)
    assert torch.equal(model.tokenizer.latent_scale, torch.ones(16))
    w = load_file(str(ckpt / "ema.safetensors"))
    w["not.a.weight"] = torch.zeros(1)
    save_file(w, str(ckpt / "ema.safetensors"))
    with pytest.raises(RuntimeError, match=r"unexpected.*not\.a\.weight"):
        load_model(run)


def test_the_disk_cache_round_trips_and_a_stale_key_is_refused(dataset, tmp_path):
    tok = ConvAutoencoder()
    freeze(tok)
    cache = standardized_cache(tok, dataset)
    key = LatentCache.key(tok, dataset)
    cache.save(tmp_path / "latents.pt", key)
    back = LatentCache.load(tmp_path / "latents.pt", key)
    assert back is not None and np.array_equal(back.start, cache.start)
    assert all(torch.equal(back.latents[c], cache.latents[c]) for c in dataset.cameras)
    assert torch.equal(back.get("head", 1, 5), cache.get("head", 1, 5))
    with torch.no_grad():  # other tokenizer weights, other key: the saved latents are not theirs
        next(tok.parameters()).add_(0.01)
    assert LatentCache.key(tok, dataset) != key
    assert LatentCache.load(tmp_path / "latents.pt", LatentCache.key(tok, dataset)) is None
    assert LatentCache.load(tmp_path / "missing.pt", key) is None


def test_a_run_adopts_another_runs_frozen_tokenizer_and_encoded_views(episodes_128, tmp_path, monkeypatch):
    source = train(episodes_128, tmp_path / "source", "tiny", _tc(1, tokenizer_steps=2), progress=False)
    encoded = _count_encodings(monkeypatch)
    run = train(episodes_128, tmp_path / "ablation", preset("tiny", future_visual_intent=False),
                _tc(2, tokenizer_steps=50, tokenizer_from=str(source)), progress=False)  # fmt: skip
    assert not encoded and not (run / "tokenizer_history.json").exists()  # no pretraining, no encoding
    state = json.loads((run / "checkpoints" / "last" / "state.json").read_text())
    assert state["tokenizer"]["adopted_from"] == str(source) and state["tokenizer"]["pretrain_steps"] == 2
    a = load_file(str(source / "checkpoints" / "last" / "model.safetensors"))
    b = load_file(str(run / "checkpoints" / "last" / "model.safetensors"))
    assert all(torch.equal(a[k], b[k]) for k in a if k.startswith("tokenizer."))
    assert (run / "latent_cache.pt").stat().st_ino == (source / "latent_cache.pt").stat().st_ino

    (source / "latent_cache.pt").unlink()  # without the source's views, they are encoded again
    train(episodes_128, tmp_path / "again", "tiny", _tc(1, tokenizer_from=str(source)), progress=False)
    assert encoded == [1]


def test_adopting_a_tokenizer_names_what_is_wrong(episodes_128, tmp_path):
    with pytest.raises(FileNotFoundError, match="no LiMA run"):
        train(
            episodes_128,
            tmp_path / "r",
            "tiny",
            _tc(1, tokenizer_from=str(tmp_path / "nope")),
            progress=False,
        )
    joint = train(episodes_128, tmp_path / "joint", "tiny", _tc(1, joint_tokenizer=True), progress=False)
    with pytest.raises(ValueError, match="jointly"):
        train(episodes_128, tmp_path / "r2", "tiny", _tc(1, tokenizer_from=str(joint)), progress=False)
    with pytest.raises(ValueError, match="joint_tokenizer"):
        TrainConfig(tokenizer_from=str(joint), joint_tokenizer=True)


def test_linking_a_cache_file_to_itself_keeps_it(tmp_path):
    src = tmp_path / "latent_cache.pt"
    src.write_bytes(b"cached views")
    link_cache_file(src, tmp_path / "link.pt")
    link_cache_file(src, src)  # e.g. --tokenizer-from naming the run's own folder
    link_cache_file(tmp_path / "link.pt", src)  # or a link back to its source
    assert src.read_bytes() == b"cached views" == (tmp_path / "link.pt").read_bytes()
    assert src.stat().st_ino == (tmp_path / "link.pt").stat().st_ino


def test_a_cache_copies_the_episodes_a_cache_of_the_same_tokenizer_holds(dataset, tmp_path):
    tok = ConvAutoencoder()
    freeze(tok)
    standardized_cache(tok, dataset)  # the tokenizer's standardization, as a frozen run's
    full = LatentCache(tok, dataset)  # every episode encoded by it
    # a folder holding the first episode only (hard-linked, as a DAgger round's folder is built)
    sub_dir = tmp_path / "first"
    sub_dir.mkdir()
    (sub_dir / dataset.paths[0].name).hardlink_to(dataset.paths[0])
    sub = EpisodeDataset(sub_dir, dataset.config)
    first = LatentCache(tok, sub)
    first.save(tmp_path / "first.pt", LatentCache.key(tok, sub))
    reusable = LatentCache.load_reusable(tmp_path / "first.pt", tok)
    assert reusable is not None and reusable.episode_keys == LatentCache.keys_of_episodes(sub)
    encoded: list[int] = []
    real_encode = tok.encode
    tok.encode = lambda x: (encoded.append(x.shape[0]), real_encode(x))[1]
    try:
        grown = LatentCache(tok, dataset, reuse=reusable)
    finally:
        del tok.encode
    n0 = dataset.episodes[0]["n"]
    total = sum(ep["n"] for ep in dataset.episodes)
    assert grown.reused == 1 and sum(encoded) == (total - n0) * len(dataset.cameras)
    for cam in dataset.cameras:  # byte for byte what encoding everything gives
        assert torch.equal(grown.latents[cam], full.latents[cam])
    # another tokenizer's cache is never reused
    other = ConvAutoencoder()
    freeze(other)
    assert LatentCache.load_reusable(tmp_path / "first.pt", other) is None
    with pytest.raises(ValueError, match="another tokenizer"):
        LatentCache(other, dataset, reuse=reusable)
