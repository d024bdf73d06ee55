"""Augmentations against hand-computed answers, and the properties every augmentation keeps."""

from __future__ import annotations

import colorsys

import pytest
import torch

from agents import augment as A

torch.set_num_threads(1)

# The bilinear path lands on pixel centres only up to float32 rounding: ~4e-3 grey levels at
# 84x84, i.e. ~1.5e-5 of the [0, 255] range.
SHIFT_ATOL = 1e-4 * 255


def gen(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def grid_image(h: int = 4, w: int = 4) -> torch.Tensor:
    """[1, 1, h, w] holding 0 .. h*w-1 row-major, so every pixel says where it came from."""
    return torch.arange(h * w, dtype=torch.float32).view(1, 1, h, w)


def frames_image(batch: int, frames: int, size: int, seed: int = 0) -> torch.Tensor:
    """A uint8 batch of one random image repeated, so any difference between samples comes
    from the augmentation's per-sample draws."""
    img = torch.randint(0, 256, (1, 3 * frames, size, size), dtype=torch.uint8, generator=gen(seed))
    return img.expand(batch, -1, -1, -1).contiguous()


# --------------------------------------------------------------------------------------------
# shift


def test_shift_by_known_amount_with_replicate_border():
    x = grid_image()  # rows [0..3], [4..7], [8..11], [12..15]
    # pad 1, dx=0 (one pixel right-shift of content), dy=2 (one pixel up).
    shifts = torch.tensor([[0, 2]])
    expected = torch.tensor([[4., 4., 5., 6.],
                             [8., 8., 9., 10.],
                             [12., 12., 13., 14.],
                             [12., 12., 13., 14.]]).view(1, 1, 4, 4)
    torch.testing.assert_close(A.shift_by(x, shifts, pad=1), expected)
    torch.testing.assert_close(A.shift_by_bilinear(x, shifts, pad=1), expected,
                               atol=SHIFT_ATOL, rtol=0)


def test_shift_by_centre_is_identity_and_extremes_replicate():
    x = grid_image()
    torch.testing.assert_close(A.shift_by(x, torch.tensor([[2, 2]]), pad=2), x)
    # dx = dy = 2 * pad: the crop starts at original (pad, pad) and runs off the bottom-right.
    expected = torch.tensor([[10., 11., 11., 11.],
                             [14., 15., 15., 15.],
                             [14., 15., 15., 15.],
                             [14., 15., 15., 15.]]).view(1, 1, 4, 4)
    torch.testing.assert_close(A.shift_by(x, torch.tensor([[4, 4]]), pad=2), expected)


def test_draw_shifts_range_and_reproducible():
    s = A.draw_shifts(1000, 4, gen(3))
    assert s.shape == (1000, 2) and s.dtype == torch.int64
    assert s.min() == 0 and s.max() == 8
    torch.testing.assert_close(s, A.draw_shifts(1000, 4, gen(3)))


@pytest.mark.parametrize("size,pad", [(20, 4), (84, 4), (9, 2)])
def test_fast_shift_equals_official_bilinear_shift(size, pad):
    x = torch.randint(0, 256, (8, 6, size, size), dtype=torch.uint8, generator=gen(1))
    fast = A.random_shift(x, pad, gen(7))
    official = A.random_shift_bilinear(x, pad, gen(7))
    # The fast shift keeps uint8: the encoder scales it into channels-last floats in one pass.
    assert fast.dtype == torch.uint8 and official.dtype == torch.float32
    torch.testing.assert_close(fast.float(), official, atol=SHIFT_ATOL, rtol=0)


def test_shift_non_square_matches_bilinear():
    x = torch.randint(0, 256, (4, 3, 10, 14), dtype=torch.uint8, generator=gen(2))
    torch.testing.assert_close(A.random_shift(x, 3, gen(5)).float(), A.random_shift_bilinear(x, 3, gen(5)),
                               atol=SHIFT_ATOL, rtol=0)


# --------------------------------------------------------------------------------------------
# crops and translations


def test_center_crop_is_hand_computed_window():
    x = grid_image(7, 7)
    # (7 - 4) // 2 = 1 as in rad utils.center_crop_image
    torch.testing.assert_close(A.center_crop(x, 4), x[:, :, 1:5, 1:5])
    torch.testing.assert_close(A.center_crop(grid_image(6, 6), 4), grid_image(6, 6)[:, :, 1:5, 1:5])


def test_eval_of_crop_is_centre_crop_and_train_crop_is_a_window_of_the_input():
    x = grid_image(6, 6).repeat(16, 3, 1, 1)
    ev = A.eval_transform(["crop"], image_size=4, pre_size=6)
    torch.testing.assert_close(ev(x), x[:, :, 1:5, 1:5])
    out = A.make_augmentation(["crop"], image_size=4, pre_size=6)(x, gen(0))
    assert out.shape == (16, 3, 4, 4)
    for b in range(16):
        top, left = divmod(int(out[b, 0, 0, 0].item()), 6)
        assert 0 <= top <= 2 and 0 <= left <= 2
        torch.testing.assert_close(out[b], x[b, :, top:top + 4, left:left + 4])


def test_center_translate_offset_and_zero_border():
    x = grid_image(3, 3) + 1  # 1..9, so zeros can only be canvas
    out = A.center_translate(x, 6)  # offset (6 - 3) // 2 = 1
    expected = torch.zeros(1, 1, 6, 6)
    expected[:, :, 1:4, 1:4] = x
    torch.testing.assert_close(out, expected)
    ev = A.eval_transform(["translate"], image_size=6, pre_size=3)
    torch.testing.assert_close(ev(x), expected)


def test_translate_places_whole_image_on_zero_canvas():
    x = (grid_image(3, 3) + 1).repeat(32, 3, 1, 1)
    out = A.translate(x, 6, gen(4))
    assert out.shape == (32, 3, 6, 6)
    offsets = set()
    for b in range(32):
        nz = out[b, 0].nonzero()
        top, left = nz.min(0).values.tolist()
        assert 0 <= top <= 3 and 0 <= left <= 3
        torch.testing.assert_close(out[b, :, top:top + 3, left:left + 3], x[b])
        assert out[b].sum() == x[b].sum()  # everything else is zero
        offsets.add((top, left))
    assert len(offsets) > 4


def test_window_zeroes_what_a_crop_drops():
    x = (grid_image(6, 6) + 1).repeat(8, 3, 1, 1)
    out = A.window(x, 4, gen(2))
    assert out.shape == x.shape
    for b in range(8):
        nz = out[b, 0].nonzero()
        (top, left), (bottom, right) = nz.min(0).values.tolist(), nz.max(0).values.tolist()
        assert (bottom - top, right - left) == (3, 3)
        torch.testing.assert_close(out[b, :, top:top + 4, left:left + 4],
                                   x[b, :, top:top + 4, left:left + 4])
    centre = A.eval_transform(["window"], image_size=4, pre_size=6)(x)
    torch.testing.assert_close(centre[:, :, 1:5, 1:5], x[:, :, 1:5, 1:5])
    assert centre.sum() == x[:, :, 1:5, 1:5].sum()


def test_eval_is_identity_for_shift_and_pixel_augmentations():
    x = frames_image(2, 2, 8)
    for names in (["shift"], ["grayscale"], ["flip", "conv"], ["none"], []):
        torch.testing.assert_close(A.eval_transform(names, 8)(x), x.float())


# --------------------------------------------------------------------------------------------
# pixel augmentations


def test_grayscale_hand_computed_and_channels_equal_per_frame():
    x = torch.tensor([100., 50., 200., 10., 20., 30.]).view(1, 6, 1, 1).repeat(1, 1, 2, 2)
    out = A.grayscale(x, gen(0), p=1.0)
    # floor(0.2989*100 + 0.587*50 + 0.114*200) = floor(82.04); floor(2.989 + 11.74 + 3.42) = 18
    expected = torch.tensor([82., 82., 82., 18., 18., 18.]).view(1, 6, 1, 1).expand(1, 6, 2, 2)
    torch.testing.assert_close(out, expected)
    y = A.grayscale(frames_image(8, 3, 6), gen(1), p=1.0).view(8, 3, 3, 6, 6)
    assert torch.equal(y[:, :, 0], y[:, :, 1]) and torch.equal(y[:, :, 1], y[:, :, 2])
    torch.testing.assert_close(A.grayscale(x, gen(0), p=0.0), x)


def test_flip_reverses_width():
    x = grid_image(3, 4).repeat(2, 3, 1, 1)
    torch.testing.assert_close(A.flip(x, gen(0), p=1.0), x[..., [3, 2, 1, 0]])
    torch.testing.assert_close(A.flip(x, gen(0), p=0.0), x)


def test_rotate_is_a_quarter_turn_of_the_input():
    x = grid_image(4, 4).repeat(32, 3, 1, 1)
    out = A.rotate(x, gen(0), p=1.0)
    turns = []
    for b in range(32):
        k = [k for k in (1, 2, 3) if torch.equal(out[b], x[b].rot90(k, dims=(1, 2)))]
        assert len(k) == 1
        turns.append(k[0])
    assert set(turns) == {1, 2, 3}


def test_cutout_box_follows_rad_geometry():
    x = torch.full((16, 3, 64, 64), 7.0)
    out = A.cutout(x, gen(0))
    for b in range(16):
        nz = (out[b, 0] == 0).nonzero()
        (top, left), (bottom, right) = nz.min(0).values.tolist(), nz.max(0).values.tolist()
        # RAD blanks img[:, h1:2*h1, w1:2*w1] with h1, w1 in [10, 30)
        assert 10 <= top < 30 and 10 <= left < 30
        assert (bottom + 1, right + 1) == (2 * top, 2 * left)
    colour = A.cutout_color(x, gen(0))
    assert ((colour != 7.0) == (out == 0)).all()  # same box from the same draws


def test_color_jitter_with_zero_ranges_is_identity():
    x = frames_image(4, 2, 8).float()
    out = A.color_jitter(x, gen(0), brightness=0.0, contrast=0.0, saturation=0.0, hue=0.0)
    torch.testing.assert_close(out, x, atol=1e-3, rtol=0)


def test_hsv_conversions_match_colorsys():
    rgb = torch.rand(1, 3, 5, 7, generator=gen(9))
    hsv = A._rgb_to_hsv(rgb)
    for i in range(5):
        for j in range(7):
            ref = colorsys.rgb_to_hsv(*rgb[0, :, i, j].tolist())
            assert hsv[0, :, i, j].tolist() == pytest.approx(ref, abs=1e-5)
    torch.testing.assert_close(A._hsv_to_rgb(hsv), rgb, atol=1e-5, rtol=0)


def test_random_conv_is_one_filter_per_sample_without_bias():
    x = frames_image(4, 1, 8).float().repeat(1, 2, 1, 1)
    out = A.random_conv(x, gen(3))
    torch.testing.assert_close(A.random_conv(2 * x, gen(3)), 2 * out)  # linear, no bias
    assert torch.equal(out[:, :3], out[:, 3:])  # identical frames, shared filter


# --------------------------------------------------------------------------------------------
# properties of every registered augmentation

SIZES = {  # name -> (input size, image_size)
    "crop": (12, 8), "window": (12, 8), "translate": (8, 12),
}


def _apply(name: str, x_size: int = 8, batch: int = 32, frames: int = 3):
    """Input batch, the bound augmentation and the side length it should return."""
    inp, out = SIZES.get(name, (x_size, x_size))
    x = frames_image(batch, frames, inp)
    aug = A.make_augmentation([name], out, pre_size=inp if name in SIZES else None, pad=2)
    return x, aug, inp if name == "window" else out


@pytest.mark.parametrize("name", list(A.AUGMENTATIONS))
def test_every_augmentation_keeps_shape_dtype_range_and_is_pure(name):
    x, aug, out_size = _apply(name)
    before = x.clone()
    y = aug(x, gen(0))
    assert torch.equal(x, before)
    assert y.shape == (x.shape[0], x.shape[1], out_size, out_size)
    assert y.dtype == (torch.uint8 if name == "shift" else torch.float32)  # the shift leaves scaling to the encoder
    y = y.float()
    if name != "conv":  # RAD's random conv is unclipped by design
        assert y.min() >= 0 and y.max() <= 255
    yf = aug(x.float(), gen(0))
    torch.testing.assert_close(yf, y)  # uint8 and float input agree
    xf = x.float()
    aug(xf, gen(0))
    assert torch.equal(xf, before.float())


@pytest.mark.parametrize("name", list(A.AUGMENTATIONS))
def test_every_augmentation_is_seeded_and_per_sample(name):
    # 24 px so that RAD's cutout boxes (corner 10..29) land inside the image.
    x, aug, _ = _apply(name, x_size=24)
    y = aug(x, gen(11))
    torch.testing.assert_close(aug(x, gen(11)), y)
    distinct = {tuple(y[b].flatten().tolist()) for b in range(y.shape[0])}
    if name == "none":
        assert len(distinct) == 1
    else:
        assert len(distinct) > 1, "every sample got the same draw"
        assert not torch.equal(aug(x, gen(12)), y)


@pytest.mark.parametrize("name", list(A.AUGMENTATIONS))
def test_every_augmentation_shares_parameters_across_stacked_frames(name):
    x, aug, _ = _apply(name, x_size=24, frames=1)
    x = x.repeat(1, 3, 1, 1)  # three identical stacked frames per sample
    y = aug(x, gen(5))
    assert torch.equal(y[:, 0:3], y[:, 3:6]) and torch.equal(y[:, 3:6], y[:, 6:9])


# --------------------------------------------------------------------------------------------
# composition and registry


def test_composing_two_applies_both_in_order():
    x = frames_image(8, 3, 12)
    composed = A.make_augmentation(["crop", "grayscale"], image_size=8, pre_size=12)(x, gen(6))
    g = gen(6)
    by_hand = A.grayscale(A.crop(x, 8, g), g)
    torch.testing.assert_close(composed, by_hand)
    g = gen(6)
    shifted = A.make_augmentation(["flip", "shift"], image_size=12, pad=3)(x, gen(6))
    torch.testing.assert_close(shifted, A.random_shift(A.flip(x, g), 3, g))


def test_unknown_name_lists_known_ones():
    with pytest.raises(ValueError, match="known: crop, translate") as err:
        A.make_augmentation(["crop", "jitter"], 84, 100)
    assert "\n" not in str(err.value)
    with pytest.raises(ValueError):
        A.eval_transform(["blur"], 84)


def test_sizes_are_validated():
    with pytest.raises(ValueError):
        A.make_augmentation(["crop"], 84)  # no rendered size
    with pytest.raises(ValueError):
        A.make_augmentation(["translate"], 84, pre_size=100)  # canvas smaller than image
    with pytest.raises(ValueError):
        A.make_augmentation(["crop", "translate"], 84, pre_size=100)
    aug = A.make_augmentation(["crop"], 8, pre_size=12)
    with pytest.raises(ValueError):
        aug(frames_image(2, 1, 10), gen(0))


@pytest.mark.parametrize("dtype", [torch.uint8, torch.float32, torch.float64])
@pytest.mark.parametrize("shape,pad", [((6, 9, 12, 12), 4), ((5, 3, 7, 10), 2), ((3, 2, 5, 5), 0)])
def test_the_cpu_shift_equals_the_gather_to_every_bit(shape, pad, dtype):
    """shift_by on a CPU (a padded copy and a slice per sample) against the per-pixel gather it
    runs on accelerators: the same images, including shifts that reach the replicated border."""
    g = torch.Generator().manual_seed(3)
    x = (torch.rand(shape, generator=g) * 255).to(dtype)
    shifts = A.draw_shifts(shape[0], pad, g)
    assert torch.equal(A.shift_by(x, shifts, pad), A.shift_by_gather(x, shifts, pad).contiguous())
    corners = torch.tensor([[0, 0], [2 * pad, 2 * pad], [0, 2 * pad]]).repeat(shape[0], 1)[: shape[0]]
    assert torch.equal(A.shift_by(x, corners, pad), A.shift_by_gather(x, corners, pad).contiguous())
