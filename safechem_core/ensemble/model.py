"""BC-RNN networks: one member as a fused `nn.LSTM` + head, and M members as stacked weights.

A member is robomimic's BC-RNN for low-dimensional observations: normalised observation ->
LSTM (`n_layers` x `hidden_dim`) -> linear GMM head (`safechem_core.ensemble.gmm`).

The stacked form holds every member's weights in tensors with a leading member dimension, so
one `torch.baddbmm` per layer advances all members and all envs together:

* ``w{l}``: `(M, in_l + H, 4H)` = ``[W_ih | W_hh]`` transposed (gate order i, f, g, o as
  `nn.LSTM`); ``b{l}``: `(M, 4H)` = ``b_ih + b_hh``;
* ``head_w``: `(M, H, 2KA + K)`, ``head_b``: `(M, 2KA + K)`.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from .gmm import head_width


@dataclass(frozen=True)
class NetShape:
    """The sizes that fix a member network's parameter shapes."""

    obs_dim: int
    action_dim: int
    hidden_dim: int
    n_layers: int
    n_modes: int

    @property
    def head_out(self) -> int:
        return head_width(self.n_modes, self.action_dim)

    def in_dim(self, layer: int) -> int:
        return self.obs_dim if layer == 0 else self.hidden_dim

    def stacked_shapes(self, n_members: int) -> dict[str, tuple[int, ...]]:
        """Name -> shape of every stacked tensor for `n_members` members."""
        h, out = self.hidden_dim, self.head_out
        shapes: dict[str, tuple[int, ...]] = {}
        for layer in range(self.n_layers):
            shapes[f"w{layer}"] = (n_members, self.in_dim(layer) + h, 4 * h)
            shapes[f"b{layer}"] = (n_members, 4 * h)
        shapes["head_w"] = (n_members, h, out)
        shapes["head_b"] = (n_members, out)
        return shapes


class MemberNet(nn.Module):
    """One BC-RNN member: fused `nn.LSTM` (batch first) + linear GMM head."""

    def __init__(self, shape: NetShape) -> None:
        super().__init__()
        self.shape = shape
        self.lstm = nn.LSTM(shape.obs_dim, shape.hidden_dim, shape.n_layers, batch_first=True)
        self.head = nn.Linear(shape.hidden_dim, shape.head_out)

    def forward(
        self, obs: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor] | None = None
    ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        """`obs` `(B, T, D)` normalised -> raw head `(B, T, 2KA + K)` and the LSTM state."""
        out, new_state = self.lstm(obs, state)
        return self.head(out), new_state


def stack_members(members: list[MemberNet]) -> dict[str, torch.Tensor]:
    """The stacked tensors (module docstring) of `members`, detached, on their device."""
    shape = members[0].shape
    out: dict[str, list[torch.Tensor]] = {}
    with torch.no_grad():
        for net in members:
            for layer in range(shape.n_layers):
                w_ih = getattr(net.lstm, f"weight_ih_l{layer}")
                w_hh = getattr(net.lstm, f"weight_hh_l{layer}")
                b = getattr(net.lstm, f"bias_ih_l{layer}") + getattr(net.lstm, f"bias_hh_l{layer}")
                out.setdefault(f"w{layer}", []).append(torch.cat([w_ih, w_hh], dim=1).t())
                out.setdefault(f"b{layer}", []).append(b)
            out.setdefault("head_w", []).append(net.head.weight.t())
            out.setdefault("head_b", []).append(net.head.bias)
    return {k: torch.stack(v).detach().contiguous() for k, v in out.items()}


def unstack_member(tensors: dict[str, torch.Tensor], shape: NetShape, index: int) -> MemberNet:
    """Member `index` of stacked `tensors` as its own `MemberNet` (b_hh carries zeros)."""
    net = MemberNet(shape).to(tensors["head_w"].device)
    with torch.no_grad():
        for layer in range(shape.n_layers):
            w = tensors[f"w{layer}"][index]
            d = shape.in_dim(layer)
            getattr(net.lstm, f"weight_ih_l{layer}").copy_(w[:d].t())
            getattr(net.lstm, f"weight_hh_l{layer}").copy_(w[d:].t())
            getattr(net.lstm, f"bias_ih_l{layer}").copy_(tensors[f"b{layer}"][index])
            getattr(net.lstm, f"bias_hh_l{layer}").zero_()
        net.head.weight.copy_(tensors["head_w"][index].t())
        net.head.bias.copy_(tensors["head_b"][index])
    return net


class GroupedNet(nn.Module):
    """All members as stacked parameters, for training every member in one computation.

    Adam is element-wise, so one optimiser over the stacked parameters updates each member
    exactly as its own optimiser would; the summed per-member losses keep gradients separate.
    """

    def __init__(self, members: list[MemberNet]) -> None:
        super().__init__()
        self.shape = shape = members[0].shape
        tensors = stack_members(members)
        # b_ih and b_hh stay separate parameters so Adam treats them as nn.LSTM's optimiser does
        for layer in range(shape.n_layers):
            tensors[f"b{layer}"] = torch.stack(
                [getattr(n.lstm, f"bias_ih_l{layer}").detach() for n in members]
            )
            tensors[f"bh{layer}"] = torch.stack(
                [getattr(n.lstm, f"bias_hh_l{layer}").detach() for n in members]
            )
        self.params = nn.ParameterDict(
            {k: nn.Parameter(v.detach().clone()) for k, v in tensors.items()}
        )

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """`obs` `(M, B, T, D)` normalised, zero initial state -> raw head `(M, B, T, out)`.

        Layer by layer: the input projection of a whole layer is one bmm over all steps; only
        the recurrent part runs step by step.
        """
        m, bsz, steps, _ = obs.shape
        h_dim = self.shape.hidden_dim
        x = obs
        for layer in range(self.shape.n_layers):
            w = self.params[f"w{layer}"]
            d = self.shape.in_dim(layer)
            bias = self.params[f"b{layer}"] + self.params[f"bh{layer}"]
            proj = torch.baddbmm(bias.unsqueeze(1), x.reshape(m, bsz * steps, d), w[:, :d]).reshape(
                m, bsz, steps, 4 * h_dim
            )
            w_hh = w[:, d:]
            h = obs.new_zeros(m, bsz, h_dim)
            c = obs.new_zeros(m, bsz, h_dim)
            outs = []
            for t in range(steps):
                gates = proj[:, :, t] + torch.bmm(h, w_hh)
                i, f, g, o = gates.chunk(4, dim=-1)
                c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
                h = torch.sigmoid(o) * torch.tanh(c)
                outs.append(h)
            x = torch.stack(outs, dim=2)
        flat = x.reshape(m, bsz * steps, h_dim)
        raw = torch.baddbmm(self.params["head_b"].unsqueeze(1), flat, self.params["head_w"])
        return raw.reshape(m, bsz, steps, -1)

    def tensors(self) -> dict[str, torch.Tensor]:
        """The stacked tensors (module docstring), detached, biases summed."""
        out = {k: v.detach().clone() for k, v in self.params.items() if not k.startswith("bh")}
        for layer in range(self.shape.n_layers):
            out[f"b{layer}"] = out[f"b{layer}"] + self.params[f"bh{layer}"].detach()
        return out
