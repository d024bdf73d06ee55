"""Image augmentations of RAD, DrQ and DrQ-v2, batched and driven by an explicit generator.

Images are ``[B, C, H, W]`` with ``C = 3 * frame_stack`` (stacked RGB frames on the channel axis),
float in [0, 255]; uint8 input (what the replay stores) is accepted and comes back float32, except
from the random shift, which keeps uint8 for the encoder to scale.
Every random function draws its parameters from the ``generator`` it is given, never from the
global RNG, one draw per batch element, and applies that sample's parameters to all of its stacked
frames, so a seeded generator reproduces a batch exactly on CPU. Draws happen on the generator's
device and are then moved to the images' device, so a CPU generator drives CUDA images too.
Nothing here modifies its input.

Definitions follow the official code: the DrQ-v2 shift is facebookresearch/drqv2 ``drqv2.py``
``RandomShiftsAug``; the RAD suite is MishaLaskin/rad ``data_augs.py`` (and ``TransformLayer.py``
for colour jitter, ``utils.py`` for the evaluation crops). Where RAD's code has a quirk that
changes what the agent sees, the quirk is kept and said so in a comment.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import torch
import torch.nn.functional as F
from torch import Tensor

Augmentation = Callable[[Tensor, torch.Generator], Tensor]
"""What training applies to a sampled batch: images and a generator in, augmented images out."""

EvalTransform = Callable[[Tensor], Tensor]
"""What evaluation (and acting) applies to observations: deterministic, no generator."""


# --------------------------------------------------------------------------------------------
# helpers


def _as_float(x: Tensor) -> Tensor:
    """Replay frames are uint8; the maths below wants floats in [0, 255]."""
    if x.dim() != 4:
        raise ValueError(f"expected images [B, C, H, W], got shape {tuple(x.shape)}")
    return x if x.is_floating_point() else x.float()


def _float_copy(x: Tensor) -> Tensor:
    """A float copy that never aliases the input (the functions here are pure)."""
    return x.float() if not x.is_floating_point() else x.clone()


def _frames(x: Tensor) -> int:
    """Number of stacked RGB frames; colour augmentations need whole RGB triples."""
    if x.shape[1] % 3:
        raise ValueError(f"channel count {x.shape[1]} is not 3 x frame_stack")
    return x.shape[1] // 3


def _uniform(shape: tuple[int, ...], low: float, high: float, generator: torch.Generator,
             device: torch.device) -> Tensor:
    u = torch.rand(shape, generator=generator, device=generator.device)
    return (low + (high - low) * u).to(device)


def _randint(low: int, high: int, shape: tuple[int, ...], generator: torch.Generator,
             device: torch.device) -> Tensor:
    """Integers in [low, high), drawn on the generator's device."""
    return torch.randint(low, high, shape, generator=generator, device=generator.device).to(device)


def _bernoulli(batch: int, p: float, generator: torch.Generator, device: torch.device) -> Tensor:
    # RAD draws u ~ U[0, 1) and applies where u <= p (data_augs.py random_flip et al.).
    return _uniform((batch,), 0.0, 1.0, generator, device) <= p


def _gather_crop(x: Tensor, top: Tensor, left: Tensor, out_h: int, out_w: int,
                 outside: str) -> Tensor:
    """Per-sample window ``x[b, :, top_b + i, left_b + j]`` for i < out_h, j < out_w.

    Windows may reach past the image: ``outside="replicate"`` repeats the border pixel (a crop of
    the replicate-padded image, without building the padded copy), ``"zeros"`` reads zeros.
    The window is gathered pixel by pixel from a channels-last view, so each pixel's channels
    move together and the result comes out channels-last, the layout the encoder's convolutions
    want; this beat a flattened-pixel gather, unfold, two gathers and a Python loop on CPU. It
    keeps the input's dtype: on uint8 it moves a quarter of the bytes.
    """
    b, c, h, w = x.shape
    rows = top.view(b, 1) + torch.arange(out_h, device=x.device).view(1, out_h)
    cols = left.view(b, 1) + torch.arange(out_w, device=x.device).view(1, out_w)
    if outside == "zeros":
        valid = (((rows >= 0) & (rows < h)).view(b, 1, out_h, 1)
                 & ((cols >= 0) & (cols < w)).view(b, 1, 1, out_w))
    rows = rows.clamp(0, h - 1).view(b, out_h, 1)
    cols = cols.clamp(0, w - 1).view(b, 1, out_w)
    batch = torch.arange(b, device=x.device).view(b, 1, 1)
    out = x.permute(0, 2, 3, 1)[batch, rows, cols].permute(0, 3, 1, 2)  # [b, c, out_h, out_w]
    if outside == "zeros":
        out = out * valid.to(out.dtype)
    return out


def _check_square(x: Tensor, name: str) -> int:
    if x.shape[2] != x.shape[3]:
        raise ValueError(f"{name} needs square images, got {x.shape[2]}x{x.shape[3]}")
    return x.shape[2]


# --------------------------------------------------------------------------------------------
# DrQ-v2 / DrQ random shift


def draw_shifts(batch: int, pad: int, generator: torch.Generator,
                device: torch.device | str | None = None) -> Tensor:
    """Integer shifts ``[B, 2]`` as (dx, dy) in [0, 2 * pad], one pair per sample.

    Both shift implementations draw through here, so one generator state gives one set of
    shifts whichever is used. The column order (x first) is the order of ``grid_sample``'s last
    axis in the official ``RandomShiftsAug``.
    """
    device = generator.device if device is None else torch.device(device)
    return _randint(0, 2 * pad + 1, (batch, 2), generator, device)


def shift_by(x: Tensor, shifts: Tensor, pad: int, method: str | None = None) -> Tensor:
    """Crop ``x`` replicate-padded by ``pad`` at offsets ``shifts`` (dx, dy): the fast shift.

    Unlike the rest of this module it keeps the input's dtype (uint8 frames stay uint8), so the
    encoder's one-pass scaling reads a quarter of the bytes. ``method`` names one of
    ``SHIFT_METHODS``, which give bitwise the same images (``agents.kernels`` times them and
    ``harness.kernels`` keeps the faster); None is ``default_shift_method``'s for the device.
    """
    return SHIFT_METHODS[method or default_shift_method(x.device)](x, shifts, pad)


def default_shift_method(device: torch.device | str) -> str:
    """Until measured: one gather kernel beats b slice copies' launches on an accelerator; on a
    CPU the slices move whole rows, 6 ms against the gather's 21 ms for 256 stacks of 9x84x84
    (replicate bench augment)."""
    return "slice-copy" if torch.device(device).type == "cpu" else "gather"


def shift_by_slices(x: Tensor, shifts: Tensor, pad: int) -> Tensor:
    """:func:`shift_by` as the replicate-padded copy and one slice copy per sample."""
    h, w = x.shape[2:]
    padded = F.pad(x, (pad, pad, pad, pad), mode="replicate")
    out = torch.empty_like(x, memory_format=torch.contiguous_format)
    for i, (dx, dy) in enumerate(shifts.tolist()):
        out[i].copy_(padded[i, :, dy:dy + h, dx:dx + w])
    return out


def shift_by_gather(x: Tensor, shifts: Tensor, pad: int) -> Tensor:
    """:func:`shift_by` as one per-pixel gather (channels-last out)."""
    shifts = shifts.to(x.device)
    return _gather_crop(x, shifts[:, 1] - pad, shifts[:, 0] - pad, x.shape[2], x.shape[3], "replicate")


SHIFT_METHODS: dict[str, Callable[[Tensor, Tensor, int], Tensor]] = {
    "slice-copy": shift_by_slices, "gather": shift_by_gather}
"""The interchangeable implementations of :func:`shift_by`, bitwise equal
(tests/agents/test_augment.py holds them to each other on uint8, float32 and float64)."""


def shift_by_bilinear(x: Tensor, shifts: Tensor, pad: int) -> Tensor:
    """DrQ-v2's formulation of the same shift: replicate pad, then bilinear ``grid_sample``.

    The base grid holds the normalised centres of the first h (w) padded pixels; adding
    ``2 / (h + 2 pad)`` per pixel of shift lands every sample exactly on a pixel centre, which
    is why the integer crop in :func:`shift_by` agrees with it (to float32 rounding, ~1e-5 of
    the [0, 255] range). drqv2 asserts square images; the per-axis grid here is the same maths
    and reduces to it when h == w.
    """
    x = _as_float(x)
    b, _, h, w = x.shape
    x = F.pad(x, (pad, pad, pad, pad), mode="replicate")
    eps_h, eps_w = 1.0 / (h + 2 * pad), 1.0 / (w + 2 * pad)
    ys = torch.linspace(-1.0 + eps_h, 1.0 - eps_h, h + 2 * pad, device=x.device, dtype=x.dtype)[:h]
    xs = torch.linspace(-1.0 + eps_w, 1.0 - eps_w, w + 2 * pad, device=x.device, dtype=x.dtype)[:w]
    base = torch.stack(torch.meshgrid(xs, ys, indexing="xy"), dim=-1)  # [h, w, (x, y)]
    scale = torch.tensor([2.0 / (w + 2 * pad), 2.0 / (h + 2 * pad)], device=x.device,
                         dtype=x.dtype)
    grid = base.unsqueeze(0) + (shifts.to(device=x.device, dtype=x.dtype) * scale).view(b, 1, 1, 2)
    return F.grid_sample(x, grid, padding_mode="zeros", align_corners=False)


def random_shift(x: Tensor, pad: int, generator: torch.Generator, method: str | None = None) -> Tensor:
    """DrQ / DrQ-v2 random shift (±pad pixels, replicate border) as an integer crop.

    Same draws and same images as :func:`random_shift_bilinear`, several times faster (see
    ``benchmarks/augment.py``). DrQ's pad-4-and-crop is this function with pad=4
    (denisyarats/drq ``config.yaml`` ``image_pad: 4``).
    """
    return shift_by(x, draw_shifts(x.shape[0], pad, generator, x.device), pad, method)


def random_shift_bilinear(x: Tensor, pad: int, generator: torch.Generator) -> Tensor:
    """DrQ-v2's official ``RandomShiftsAug`` (drqv2.py), kept as the reference for the fast path."""
    return shift_by_bilinear(x, draw_shifts(x.shape[0], pad, generator, x.device), pad)


# --------------------------------------------------------------------------------------------
# RAD: crops and translations


def crop(x: Tensor, out_size: int, generator: torch.Generator) -> Tensor:
    """RAD random crop (data_augs.py ``random_crop``): e.g. rendered 100x100 -> 84x84."""
    b, _, h, w = x.shape
    if out_size > min(h, w):
        raise ValueError(f"crop to {out_size} from {h}x{w}: the crop must be smaller")
    # RAD draws w1 then h1, each in [0, h - out] (random_crop's crop_max = h - out + 1).
    left = _randint(0, w - out_size + 1, (b,), generator, x.device)
    top = _randint(0, h - out_size + 1, (b,), generator, x.device)
    return _as_float(_gather_crop(x, top, left, out_size, out_size, "replicate"))


def center_crop(x: Tensor, out_size: int) -> Tensor:
    """What evaluation sees after training on random crops (rad utils.py ``center_crop_image``)."""
    _, _, h, w = x.shape
    if out_size > min(h, w):
        raise ValueError(f"center crop to {out_size} from {h}x{w}: the crop must be smaller")
    top, left = (h - out_size) // 2, (w - out_size) // 2
    return _float_copy(x[:, :, top:top + out_size, left:left + out_size])


def translate(x: Tensor, out_size: int, generator: torch.Generator) -> Tensor:
    """RAD random translate (data_augs.py ``random_translate``): the whole image placed at a
    random position on a zero canvas of out_size, e.g. 100x100 inside 108x108."""
    b, _, h, w = x.shape
    if out_size < max(h, w):
        raise ValueError(f"translate {h}x{w} into {out_size}: the canvas must be larger")
    # RAD draws h1s then w1s, each in [0, size - h].
    top = _randint(0, out_size - h + 1, (b,), generator, x.device)
    left = _randint(0, out_size - w + 1, (b,), generator, x.device)
    return _as_float(_gather_crop(x, -top, -left, out_size, out_size, "zeros"))


def center_translate(x: Tensor, out_size: int) -> Tensor:
    """The canvas centre that evaluation uses after training on translations
    (rad utils.py ``center_translate``: offset (size - h) // 2)."""
    b, _, h, w = x.shape
    if out_size < max(h, w):
        raise ValueError(f"translate {h}x{w} into {out_size}: the canvas must be larger")
    top, left = (out_size - h) // 2, (out_size - w) // 2
    x = _as_float(x)
    out = x.new_zeros((b, x.shape[1], out_size, out_size))
    out[:, :, top:top + h, left:left + w] = x
    return out


def _window_mask(b: int, h: int, w: int, out_size: int, top: Tensor, left: Tensor,
                 device: torch.device) -> Tensor:
    r = torch.arange(h, device=device).view(1, h)
    c = torch.arange(w, device=device).view(1, w)
    rows = (r >= top.view(b, 1)) & (r < top.view(b, 1) + out_size)
    cols = (c >= left.view(b, 1)) & (c < left.view(b, 1) + out_size)
    return rows.view(b, 1, h, 1) & cols.view(b, 1, 1, w)


def window(x: Tensor, out_size: int, generator: torch.Generator) -> Tensor:
    """RAD's random window (paper §5 crop decomposition; not in data_augs.py): the pixels a
    random crop of out_size would drop are zeroed, the image keeps its size and position."""
    b, _, h, w = x.shape
    if out_size > min(h, w):
        raise ValueError(f"window of {out_size} in {h}x{w}: the window must be smaller")
    left = _randint(0, w - out_size + 1, (b,), generator, x.device)
    top = _randint(0, h - out_size + 1, (b,), generator, x.device)
    x = _as_float(x)
    return x * _window_mask(b, h, w, out_size, top, left, x.device).to(x.dtype)


def center_window(x: Tensor, out_size: int) -> Tensor:
    """The evaluation counterpart of :func:`window`: keeps the pixels a centre crop keeps."""
    b, _, h, w = x.shape
    if out_size > min(h, w):
        raise ValueError(f"window of {out_size} in {h}x{w}: the window must be smaller")
    top = torch.full((b,), (h - out_size) // 2, device=x.device)
    left = torch.full((b,), (w - out_size) // 2, device=x.device)
    x = _as_float(x)
    return x * _window_mask(b, h, w, out_size, top, left, x.device).to(x.dtype)


# --------------------------------------------------------------------------------------------
# RAD: pixel augmentations (size kept)


def identity(x: Tensor, generator: torch.Generator | None = None) -> Tensor:
    """RAD's ``no_aug``: the baseline of the ablation grid."""
    y = _as_float(x)
    return y.clone() if y is x else y


def grayscale(x: Tensor, generator: torch.Generator, p: float = 0.3) -> Tensor:
    """RAD random grayscale (data_augs.py ``random_grayscale``, default p=.3).

    Luma weights 0.2989/0.587/0.114 and the truncation to whole grey levels are RAD's
    (``grayscale`` casts to uint8); the grey value is copied into all three channels.
    """
    x = _as_float(x)
    b, _, h, w = x.shape
    f = _frames(x)
    rgb = x.view(b, f, 3, h, w)
    grey = (0.2989 * rgb[:, :, 0] + 0.587 * rgb[:, :, 1] + 0.114 * rgb[:, :, 2]).floor()
    grey = grey.unsqueeze(2).expand(b, f, 3, h, w).reshape(b, 3 * f, h, w)
    mask = _bernoulli(b, p, generator, x.device).view(b, 1, 1, 1)
    return torch.where(mask, grey, x)


def _cutout_box(x: Tensor, generator: torch.Generator, min_cut: int, max_cut: int) -> Tensor:
    b, _, h, w = x.shape
    # RAD draws w1 then h1 in [min_cut, max_cut) and blanks img[:, h1:2*h1, w1:2*w1]: the
    # box's corner and its side are the same number. Kept, since it fixes where boxes fall.
    w1 = _randint(min_cut, max_cut, (b,), generator, x.device)
    h1 = _randint(min_cut, max_cut, (b,), generator, x.device)
    r = torch.arange(h, device=x.device).view(1, h)
    c = torch.arange(w, device=x.device).view(1, w)
    rows = (r >= h1.view(b, 1)) & (r < 2 * h1.view(b, 1))
    cols = (c >= w1.view(b, 1)) & (c < 2 * w1.view(b, 1))
    return rows.view(b, 1, h, 1) & cols.view(b, 1, 1, w)


def cutout(x: Tensor, generator: torch.Generator, min_cut: int = 10, max_cut: int = 30) -> Tensor:
    """RAD random cutout (data_augs.py ``random_cutout``, min_cut=10, max_cut=30): a black box."""
    x = _as_float(x)
    return x.masked_fill(_cutout_box(x, generator, min_cut, max_cut), 0.0)


def cutout_color(x: Tensor, generator: torch.Generator, min_cut: int = 10,
                 max_cut: int = 30) -> Tensor:
    """RAD random colour cutout (data_augs.py ``random_cutout_color``): a box of one random colour.

    Two departures, both deliberate: RAD draws one colour per channel (so each stacked frame gets
    its own), here one RGB colour per sample is shared by its frames; and RAD's colour is
    ``randint(0, 255) / 255`` written into uint8 frames (``utils.py`` ``sample_rad`` runs cutouts
    before scaling), which truncates it to black, here it is ``randint(0, 255)`` grey levels.
    """
    x = _as_float(x)
    b = x.shape[0]
    box = _cutout_box(x, generator, min_cut, max_cut)
    colour = _randint(0, 255, (b, 3), generator, x.device).to(x.dtype)
    colour = colour.repeat(1, _frames(x)).view(b, -1, 1, 1)
    return torch.where(box, colour, x)


def flip(x: Tensor, generator: torch.Generator, p: float = 0.2) -> Tensor:
    """RAD random horizontal flip (data_augs.py ``random_flip``, default p=.2)."""
    x = _as_float(x)
    mask = _bernoulli(x.shape[0], p, generator, x.device).view(-1, 1, 1, 1)
    return torch.where(mask, x.flip(3), x)


def rotate(x: Tensor, generator: torch.Generator, p: float = 0.3) -> Tensor:
    """RAD random rotation (data_augs.py ``random_rotation``, default p=.3): with probability p
    a rotation by 90, 180 or 270 degrees, chosen uniformly."""
    x = _as_float(x)
    _check_square(x, "rotate")
    b = x.shape[0]
    apply = _bernoulli(b, p, generator, x.device)
    quarter_turns = _randint(1, 4, (b,), generator, x.device) * apply
    out = x.clone()
    for k in (1, 2, 3):
        idx = (quarter_turns == k).nonzero(as_tuple=True)[0]
        if idx.numel():
            out[idx] = x[idx].rot90(k, dims=(2, 3))
    return out


def random_conv(x: Tensor, generator: torch.Generator) -> Tensor:
    """RAD random convolution (data_augs.py ``random_convolution``, after "network randomization").

    One 3x3 RGB->RGB filter per sample, Xavier-normal (std sqrt(2 / (27 + 27))), no bias, zero
    padding 1, shared by the sample's stacked frames. As in RAD the output is not clipped: it
    leaves [0, 255] and may be negative. A convolution is linear, so running it on [0, 255]
    gives RAD's [0, 1] result times 255.
    """
    x = _as_float(x)
    b, c, h, w = x.shape
    f = _frames(x)
    std = math.sqrt(2.0 / (9 * 3 + 9 * 3))
    weight = torch.randn((b, 3, 3, 3, 3), generator=generator, device=generator.device)
    weight = (weight * std).to(device=x.device, dtype=x.dtype)
    weight = weight.unsqueeze(1).expand(b, f, 3, 3, 3, 3).reshape(b * f * 3, 3, 3, 3)
    out = F.conv2d(x.reshape(1, b * c, h, w), weight, padding=1, groups=b * f)
    return out.view(b, c, h, w)


def _rgb_to_hsv(rgb: Tensor, eps: float = 1e-8) -> Tensor:
    """[N, 3, H, W] in [0, 1] -> HSV in [0, 1]; ties go as in RAD's rgb2hsv (blue, green, red)."""
    r, g, b = rgb.unbind(1)
    cmax = rgb.amax(1)
    delta = cmax - rgb.amin(1)
    hue = torch.where(cmax == b, (r - g) / (delta + eps) + 4,
                      torch.where(cmax == g, (b - r) / (delta + eps) + 2,
                                  ((g - b) / (delta + eps)) % 6))
    hue = torch.where(cmax == 0, torch.zeros_like(hue), hue) / 6.0
    sat = torch.where(cmax == 0, torch.zeros_like(cmax), delta / (cmax + eps))
    return torch.stack((hue, sat, cmax), dim=1)


def _hsv_to_rgb(hsv: Tensor) -> Tensor:
    """HSV in [0, 1] -> RGB in [0, 1]; the closed form of the six-sector table in RAD's hsv2rgb."""
    hsv = hsv.clamp(0.0, 1.0)
    h, s, v = hsv.unbind(1)
    n = torch.tensor([5.0, 3.0, 1.0], device=hsv.device, dtype=hsv.dtype).view(1, 3, 1, 1)
    k = (n + 6.0 * h.unsqueeze(1)) % 6.0
    rgb = v.unsqueeze(1) - (v * s).unsqueeze(1) * torch.minimum(k, 4.0 - k).clamp(0.0, 1.0)
    return rgb.clamp(0.0, 1.0)


def _jitter_hsv_then_contrast(img: Tensor, brightness: Tensor, contrast: Tensor,
                              saturation: Tensor, hue: Tensor, contrast_first: bool) -> Tensor:
    def adjust_contrast(z: Tensor) -> Tensor:
        # RAD's adjust_contrast blends towards each channel's own mean (not a grey mean).
        mean = z.mean(dim=(2, 3), keepdim=True)
        return ((z - mean) * contrast.view(-1, 1, 1, 1) + mean).clamp(0.0, 1.0)

    def adjust_hsv(z: Tensor) -> Tensor:
        hh, ss, vv = _rgb_to_hsv(z).unbind(1)
        vv = (vv * brightness.view(-1, 1, 1)).clamp(0.0, 1.0)
        # RAD's adjust_hue adds factor * 255 / 360 (not factor) turns of the hue circle.
        hh = (hh + hue.view(-1, 1, 1) * 255.0 / 360.0) % 1.0
        ss = (ss * saturation.view(-1, 1, 1)).clamp(0.0, 1.0)
        return _hsv_to_rgb(torch.stack((hh, ss, vv), dim=1))

    if contrast_first:
        return adjust_hsv(adjust_contrast(img))
    return adjust_contrast(adjust_hsv(img))


def color_jitter(x: Tensor, generator: torch.Generator, brightness: float = 0.4,
                 contrast: float = 0.4, saturation: float = 0.4, hue: float = 0.5) -> Tensor:
    """RAD colour jitter (data_augs.py ``random_color_jitter`` -> TransformLayer.py
    ``ColorJitterLayer(brightness=0.4, contrast=0.4, saturation=0.4, hue=0.5, p=1.0)``).

    Per sample: brightness, contrast, saturation factors in [1 - a, 1 + a], hue in [-h, h], and
    whether contrast goes before or after the HSV steps (RAD flips that coin once per batch; here
    once per sample). Each stacked frame is jittered on its own with its sample's parameters.
    """
    x = _as_float(x)
    b, c, h, w = x.shape
    f = _frames(x)
    dev = x.device
    factors = {
        "brightness": _uniform((b,), max(0.0, 1 - brightness), 1 + brightness, generator, dev),
        "contrast": _uniform((b,), max(0.0, 1 - contrast), 1 + contrast, generator, dev),
        "saturation": _uniform((b,), max(0.0, 1 - saturation), 1 + saturation, generator, dev),
        "hue": _uniform((b,), -hue, hue, generator, dev),
    }
    contrast_first = _bernoulli(b, 0.5, generator, dev)
    imgs = (x / 255.0).reshape(b * f, 3, h, w)
    per_frame = {k: v.to(x.dtype).repeat_interleave(f) for k, v in factors.items()}
    first = contrast_first.repeat_interleave(f)
    out = torch.empty_like(imgs)
    for order in (True, False):
        idx = (first == order).nonzero(as_tuple=True)[0]
        if idx.numel():
            out[idx] = _jitter_hsv_then_contrast(imgs[idx], *(per_frame[k][idx] for k in (
                "brightness", "contrast", "saturation", "hue")), contrast_first=order)
    return (out * 255.0).view(b, c, h, w)


# --------------------------------------------------------------------------------------------
# registry


AUGMENTATIONS: dict[str, Callable[..., Tensor]] = {
    # RAD names (curl_sac.py aug_to_func; "conv" is RAD's "rand_conv", "none" its "no_aug")
    "crop": crop,
    "translate": translate,
    "window": window,
    "grayscale": grayscale,
    "cutout": cutout,
    "cutout_color": cutout_color,
    "flip": flip,
    "rotate": rotate,
    "conv": random_conv,
    "color_jitter": color_jitter,
    # DrQ / DrQ-v2
    "shift": random_shift,
    "none": identity,
}
"""Every augmentation by the name a protocol file uses. ``crop``, ``translate`` and ``window``
take ``(x, out_size, generator)``, ``shift`` takes ``(x, pad, generator)``, the rest
``(x, generator)``; :func:`make_augmentation` binds the sizes."""

_SIZED = ("crop", "translate", "window")


def _check_names(names: Sequence[str]) -> None:
    if isinstance(names, str):
        raise TypeError("names is a sequence of augmentation names, e.g. ['crop']")
    for name in names:
        if name not in AUGMENTATIONS:
            raise ValueError(f"unknown augmentation {name!r}; known: {', '.join(AUGMENTATIONS)}")
    sized = [n for n in names if n in _SIZED]
    if len(sized) > 1:
        raise ValueError(f"at most one of {', '.join(_SIZED)} per composition, got {sized}")


def _check_sizes(names: Sequence[str], image_size: int, pre_size: int | None) -> None:
    if "crop" in names or "window" in names:
        if pre_size is None or pre_size < image_size:
            raise ValueError(f"crop/window need pre_size >= image_size (e.g. rendered 100 -> 84),"
                             f" got pre_size={pre_size}, image_size={image_size}")
    if "translate" in names:
        if pre_size is None or pre_size > image_size:
            raise ValueError(f"translate needs pre_size <= image_size (e.g. 100 into a 108"
                             f" canvas), got pre_size={pre_size}, image_size={image_size}")


def _bind(name: str, image_size: int, pad: int, shift_method: str | None) -> Augmentation:
    fn = AUGMENTATIONS[name]
    if name in _SIZED:
        return lambda x, g: fn(x, image_size, g)
    if name == "shift":
        return lambda x, g: fn(x, pad, g, shift_method)
    return lambda x, g: fn(x, g)


def make_augmentation(names: Sequence[str], image_size: int, pre_size: int | None = None,
                      pad: int = 4, shift_method: str | None = None) -> Augmentation:
    """The training augmentation for a protocol: the named augmentations applied in order.

    ``image_size`` is what the encoder sees (84 for crop; the canvas, e.g. 108, for translate),
    ``pre_size`` what the env renders (100 for RAD's crop and translate); ``pad`` is the shift
    amplitude (4 in DrQ and DrQ-v2), ``shift_method`` its implementation (:func:`shift_by`). Two
    names give one cell of RAD's pairwise ablation grid. RAD's sampler (utils.py ``sample_rad``)
    runs crop and cutout before the other augmentations whatever the flag order; here the order
    given is the order applied.
    """
    _check_names(names)
    _check_sizes(names, image_size, pre_size)
    steps = [_bind(n, image_size, pad, shift_method) for n in names] or [identity]

    def augment(x: Tensor, generator: torch.Generator) -> Tensor:
        if pre_size is not None and any(n in _SIZED for n in names) and x.shape[-1] != pre_size:
            raise ValueError(f"expected {pre_size}x{pre_size} images, got {tuple(x.shape[-2:])}")
        for step in steps:
            x = step(x, generator)
        return x

    return augment


def eval_transform(names: Sequence[str], image_size: int,
                   pre_size: int | None = None) -> EvalTransform:
    """What evaluation and acting apply to an observation trained with ``names``.

    The centre crop after random crops and the canvas centre after translations (rad
    ``train.py`` eval loop, utils.py ``center_crop_image`` / ``center_translate``); the centre
    window after windows; the observation unchanged for shifts and pixel augmentations.
    """
    _check_names(names)
    _check_sizes(names, image_size, pre_size)
    if "crop" in names:
        return lambda x: center_crop(x, image_size)
    if "translate" in names:
        return lambda x: center_translate(x, image_size)
    if "window" in names:
        return lambda x: center_window(x, image_size)
    return lambda x: identity(x)
