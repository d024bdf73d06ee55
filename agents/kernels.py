"""Steps of an update that have interchangeable implementations, bitwise equal by construction:
each agent offers its own as ``Choice``s, and ``harness.kernels`` times the options on the
update's own shapes once per machine and keeps the fastest.

Only an implementation whose results are bitwise the default's may be an option, because a
choice made by a stopwatch must never change a seeded run's numbers: which option wins can
depend on the ISA, the device, the load. The picker checks the claim on every measurement and
refuses an option that breaks it. So fused Adam, about 3x faster than the for-loop on a CPU,
is not an option here: it rounds differently (a few ulps after one step), and where it is used
(agents.sac) it is the fixed setting of every run. Nor are ``torch.compile``, the thread count
or the encoder's memory layout, which reorder sums.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

from agents import augment, ensemble


@dataclass(frozen=True)
class Choice:
    name: str
    options: tuple[str, ...]
    default: str
    """What runs until a pick says otherwise: what the official code runs on this device."""
    trial: Callable[[str], Callable[[], Sequence[Tensor]]]
    """``trial(option)`` builds, from fixed data on the update's shapes, a thunk that runs the
    step once and returns its outputs; every option's thunk, called equally often, must return
    bitwise the same tensors."""
    shapes: str
    """What the timing depends on besides the machine (the cache key's part)."""


# --------------------------------------------------------------------------------------- Adam

ADAM_OPTIONS = ("for-loop", "foreach")
"""torch's two unfused Adam paths: a Python loop over the tensors (its default on a CPU) and one
C++ loop over them (its default on CUDA), with the same arithmetic per element."""


def default_adam(device: torch.device | str) -> str:
    return "for-loop" if torch.device(device).type == "cpu" else "foreach"


def use_adam(optimizers: Sequence[torch.optim.Optimizer], option: str) -> None:
    """Switch Adam optimizers to ``option`` in place: their state and hyper-parameters stay."""
    if option not in ADAM_OPTIONS:
        raise ValueError(f"Adam option {option!r} is not one of {ADAM_OPTIONS}")
    for opt in optimizers:
        opt.defaults["foreach"] = option == "foreach"
        for group in opt.param_groups:
            group["foreach"] = option == "foreach"


def adam_choice(optimizers: Sequence[torch.optim.Optimizer], device: torch.device | str) -> Choice:
    """Adam's step over copies of the optimizers' parameters, with their hyper-parameters."""
    groups = [(dict((k, v) for k, v in g.items() if k not in ("params", "foreach", "fused")),
               [(tuple(p.shape), p.dtype, p.device) for p in g["params"]])
              for opt in optimizers for g in opt.param_groups]

    def trial(option: str) -> Callable[[], Sequence[Tensor]]:
        gen = torch.Generator().manual_seed(0)
        made = []
        for hyper, shapes in groups:
            params = [torch.randn(s, generator=gen, dtype=d).to(dev).requires_grad_() for s, d, dev in shapes]
            for p in params:
                p.grad = torch.randn(p.shape, generator=gen, dtype=p.dtype).to(p.device)
            made.append({**hyper, "params": params})
        opt = torch.optim.Adam(made, foreach=option == "foreach")
        flat = [p for g in made for p in g["params"]]

        def step() -> Sequence[Tensor]:
            opt.step()
            return flat
        return step

    shapes = ";".join(f"{s}:{d}" for _, ps in groups for s, d, _ in ps)
    return Choice("adam", ADAM_OPTIONS, default_adam(device), trial, shapes)


# -------------------------------------------------------------------------------------- shift

def shift_choice(batch: int, image: tuple[int, int, int], pad: int, device: torch.device | str) -> Choice:
    """The random shift's crop (``augment.SHIFT_METHODS``) of a uint8 batch as the replay holds it."""
    def trial(option: str) -> Callable[[], Sequence[Tensor]]:
        gen = torch.Generator().manual_seed(0)
        x = torch.randint(0, 256, (batch, *image), generator=gen, dtype=torch.uint8).to(device)
        shifts = augment.draw_shifts(batch, pad, gen)
        method = augment.SHIFT_METHODS[option]
        return lambda: (method(x, shifts, pad),)

    return Choice("shift", tuple(augment.SHIFT_METHODS), augment.default_shift_method(device), trial,
                  f"{batch}x{'x'.join(map(str, image))}:uint8:pad{pad}")


# -------------------------------------------------------------------------------- critic head

def head_choice(members: int, batch: int, hidden: int, device: torch.device | str) -> Choice:
    """The gradient of the critics' one-output layer (``ensemble.HEAD_BACKWARDS``), on the update's
    shapes. The upstream gradient holds zeros of both signs and values whose products underflow,
    where a product and a GEMM could part in the sign of a zero."""
    def trial(option: str) -> Callable[[], Sequence[Tensor]]:
        gen = torch.Generator().manual_seed(0)
        x = torch.relu(torch.randn(members, batch, hidden, generator=gen))
        w = torch.randn(members, hidden, 1, generator=gen)
        w[:, :2], w[:, 2:4], w[:, 4:6] = 0.0, -0.0, -1e-30
        b = torch.randn(members, 1, 1, generator=gen)
        grad = torch.randn(members, batch, 1, generator=gen)
        grad[:, :3], grad[:, 3:6], grad[:, 6:9] = 0.0, -0.0, 1e-30
        x, w, b = (t.to(device).requires_grad_() for t in (x, w, b))
        grad = grad.to(device)
        return lambda: torch.autograd.grad(ensemble.head(x, w, b, option), (x, w, b), grad)

    return Choice("critic_head", ensemble.HEAD_BACKWARDS, "bmm", trial, f"{members}x{batch}x{hidden}:float32")


OPTIONS: dict[str, tuple[str, ...]] = {"adam": ADAM_OPTIONS, "shift": tuple(augment.SHIFT_METHODS),
                                       "critic_head": ensemble.HEAD_BACKWARDS}
"""Every choice an agent may offer, with its options (what ``REPLICATE_KERNELS`` may name)."""
