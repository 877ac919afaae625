"""Latent slots: tiling and untiling are exact; slots line up with the paper's sets."""

from __future__ import annotations

import pytest
import torch

from lima.latent_layout import DREAMER_SLOTS, REFINER_SLOTS, LatentLayout, LayoutError, tile, untile


def test_slot_sets_follow_the_paper():
    assert len(DREAMER_SLOTS) == len(REFINER_SLOTS) == 8
    assert DREAMER_SLOTS[:4] == REFINER_SLOTS[:4] == ("blank", "left_wrist", "right_wrist", "primary")
    assert DREAMER_SLOTS[-1] == REFINER_SLOTS[-1] == "primary_future"
    assert REFINER_SLOTS[4:7] == ("arm_action", "left_hand_action", "right_hand_action")


@pytest.mark.parametrize("dim", [12, 22, 56, 56 * 32, 16 * 28 * 28])
def test_tile_untile_round_trip_is_exact(dim):
    torch.manual_seed(0)
    x = torch.randn(3, dim, dtype=torch.float64)
    slot = tile(x, 16, 28, 28)
    assert slot.shape == (3, 16, 28, 28)
    assert torch.equal(untile(slot, dim), x)  # exact: every complete copy is identical
    flat = slot.reshape(3, -1)
    k = flat.shape[1] // dim
    for j in range(k):
        assert torch.equal(flat[:, j * dim : (j + 1) * dim], x)


def test_averaging_the_copies_denoises():
    torch.manual_seed(1)
    x = torch.randn(2, 56)
    noisy = tile(x, 16, 28, 28) + 0.1 * torch.randn(2, 16, 28, 28)
    err = (untile(noisy, 56) - x).abs().mean()
    assert err < 0.1 / 10  # 224 copies: noise shrinks by ~sqrt(224)


def test_layout_reads_and_writes_slots():
    lay = LatentLayout(REFINER_SLOTS, channels=16, height=4, width=4)
    z = lay.empty(2)
    arm = torch.randn(2, 12)
    lay.write_vector(z, "arm_action", arm)
    assert torch.allclose(lay.read_vector(z, "arm_action", 12), arm)
    assert torch.count_nonzero(lay.slot(z, "primary")) == 0
    view = torch.randn(2, 16, 4, 4)
    lay.write(z, "primary", view)
    assert torch.equal(z[:, :, REFINER_SLOTS.index("primary")], view)
    with pytest.raises(LayoutError, match="unknown slot"):
        lay.slot(z, "action")
    with pytest.raises(LayoutError, match=r"latent must be \(B, 16, 8, 4, 4\)"):
        lay.slot(torch.zeros(2, 16, 7, 4, 4), "primary")
    with pytest.raises(LayoutError, match="does not fit"):
        tile(torch.zeros(1, 300), 16, 4, 4)


@pytest.mark.parametrize(
    "steps,dim,hw,patch", [(32, 12, 16, 4), (32, 22, 16, 4), (8, 56, 16, 4), (16, 22, 8, 2)]
)
def test_per_step_slots_round_trip_and_keep_each_step_in_its_own_token(steps, dim, hw, patch):
    from lima.dit import SlotPatchEmbed
    from lima.latent_layout import read_steps, write_steps

    torch.manual_seed(0)
    values = torch.randn(2, steps, dim)
    slot = write_steps(values, 16, hw, hw, patch)  # (B, C, H, W)
    assert slot.shape == (2, 16, hw, hw)
    torch.testing.assert_close(read_steps(slot, steps, dim, patch), values, rtol=0, atol=0)
    # the DiT's patch tokens: token j holds only the values of its own steps, in the same order
    tokens = SlotPatchEmbed(16, 1, hw, hw, patch, 8).patchify(slot[:, :, None])  # (B, T, C p p)
    t = tokens.shape[1]
    g, r = max(1, steps // t), max(1, t // steps)
    for j in range(t):
        own = values[:, (j // r) * g : (j // r) * g + g].reshape(2, -1)  # (B, g D)
        torch.testing.assert_close(tokens[:, j, : own.shape[1]], own, rtol=0, atol=0)


def test_per_step_slots_refuse_steps_that_do_not_divide_the_tokens():
    from lima.latent_layout import write_steps

    with pytest.raises(LayoutError, match="do not divide"):
        write_steps(torch.zeros(1, 12, 5), 16, 16, 16, 4)
