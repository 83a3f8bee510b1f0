"""ELD: a per-frame encoder, an LSTNet over time, a per-frame decoder (the paper's section 3.2).

    x (batch, frames, 3*joints)
      -> encoder: Linear 3J->128->256->512 per frame (ReLU, dropout)
      -> LSTNet: Conv1d(512 -> 48 filters, kernel 2) over time, ReLU
                 GRU(48 -> 512) over all frames                  (the recurrent layer)
                 GRU(48 -> 512) over each of the p interleaved    (the recurrent-skip layer,
                   phases t = phi, phi+p, phi+2p, ... then re-interleaved   "time-span p")
      -> decoder: Linear (512 + 512)->256->128->3J per frame, tanh

Reading of the paper. The reference LSTNet (Lai et al., laiguokun/LSTNet) forecasts one vector per
window: it keeps the GRU's last state and runs its skip-GRU over the last ``pt * p`` conv steps,
``pt = (window - kernel) // p``. With the paper's "time-step 5" as the window, kernel 2 and p = 5,
``pt = 0`` and the skip path would be empty, so the numbers cannot be taken literally. We read
"time-step 5" as the recurrent-skip layer's period (the number of interleaved phases, p = 5) and
take the window from the paper's own 120-frame segments. For denoising, the model is sequence to
sequence: the GRU's whole output sequence is kept; the skip-GRU runs over the p phases of the
whole window (each phase a sequence of window / p steps) and its outputs are put back in frame
order, so every frame gets both a recurrent and a recurrent-skip feature. The convolution is
padded to keep the window length (on the left, causal, as in LSTNet; on both sides when
``bidirectional``). The decoder's input is the concatenation of the two features (the reference's
``Linear(hidR + skip * hidS, m)`` applied per frame). The highway (autoregressive) part of LSTNet
is not in the paper and is left out of ``eld_paper``; the ``residual`` option plays its role.

``ELDConfig`` holds every choice; :data:`CONFIGS` names the paper-faithful model ``eld_paper``, the
improved default ``eld``, the BRA-style bidirectional recurrent autoencoder ``bra`` and the learned
peer ``smoothnet`` (:class:`SmoothNet`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

#: Options removed since (docs/RESULTS.md gives the commit to rerun them), with the value that is
#: now the only behaviour.
REMOVED_OPTIONS = {"fit_residual_inputs": True, "identity_track": False}


@dataclass(frozen=True)
class ELDConfig:
    arch: str = "eld"  # "eld" (encoder, LSTNet, decoder), "bra" (bidirectional recurrent autoencoder) or "smoothnet"
    n_joints: int = 22  # model joints (eld_blender.core.jointset.MODEL_JOINTS); the paper has 31
    window: int = 120  # frames per window: the paper's 120-frame segments
    encoder_dims: tuple[int, ...] = (128, 256, 512)  # paper: 93 -> 128 -> 256 -> 512
    conv_filters: int = 48  # paper: 48 filters
    conv_kernel: int = 2  # paper: kernel 2 (x 93 inputs, i.e. over all features)
    rnn_hidden: int = 512  # paper: 512 hidden units in the recurrent layer
    skip: int = 5  # paper: time-span p = 5 (our reading of "time-step 5" too)
    skip_hidden: int = 512  # paper: 512 hidden units in the recurrent-skip layer
    decoder_dims: tuple[int, ...] = (256, 128)  # paper: -> 256 -> 128 -> 93
    dropout: float = 0.5  # paper: 0.5
    bidirectional: bool = False  # paper: causal recurrent layers
    mask_input: bool = False  # add one 0/1 "missing" channel per joint to the input
    rate_input: bool = False  # add one channel with the take's frame rate (eld_blender.core.rates.rate_channel)
    residual: bool = False  # predict a correction added to the (gap-filled) input, not the pose; no tanh
    # Adaptive smoothing (ours): the gap-filled input is smoothed by fixed Gaussian kernels of these
    # widths (frames); the decoder mixes them per frame and joint (softmax weights) and adds a
    # correction. The encoder also sees each of these scales' residual, which shows the noise
    # level. () = off.
    smoothing_scales: tuple[float, ...] = ()
    # More tracks, Gaussian-weighted local polynomial fits of these widths (see GaussianBank):
    # local-linear ones are the same Gaussian inside the window and stay exact for straight-line
    # motion up to its ends, where a plain Gaussian over the replicate-padded window makes a moving
    # joint's track lag behind it; local-quadratic ones are sharper in frequency, like
    # Savitzky-Golay, and keep peaks that a Gaussian of the same width flattens.
    linear_scales: tuple[float, ...] = ()
    quadratic_scales: tuple[float, ...] = ()
    # The mix's logits are multiplied by this. Adam moves each weight by about its learning rate a
    # step, whatever the gradient, so a gain lets the choice among many tracks be learned faster:
    # with 12 tracks and a gain of 1 the mix stayed near uniform (every width in every cell).
    mix_gain: float = 1.0
    bra_hidden: int = 512  # bra only: GRU width
    # smoothnet only (Zeng et al., ECCV 2022): one MLP along time, shared by every coordinate
    smoothnet_hidden: int = 512  # SmoothNet: Linear(T, 512)
    smoothnet_residual: int = 256  # SmoothNet's released checkpoints: residual blocks 512 -> 256 -> 512
    smoothnet_blocks: int = 3  # ... and 3 of them

    @property
    def n_tracks(self) -> int:
        return len(self.smoothing_scales) + len(self.linear_scales) + len(self.quadratic_scales)

    @property
    def n_residual_inputs(self) -> int:
        """How many tracks' residuals the encoder sees beside the pose: every track's."""
        return self.n_tracks

    @property
    def n_inputs(self) -> int:
        return 3 * self.n_joints + (self.n_joints if self.mask_input else 0) + (1 if self.rate_input else 0)

    @property
    def n_outputs(self) -> int:
        return 3 * self.n_joints

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict) -> ELDConfig:
        """A config from ``to_dict``; a checkpoint saved before an option was removed loads where it
        used the behaviour that remains, and is refused otherwise."""
        values = dict(values)
        for key, kept in REMOVED_OPTIONS.items():
            if key in values and values.pop(key) != kept:
                raise ValueError(f"the checkpoint uses {key}={not kept}, which this code no longer has")
        for key in ("encoder_dims", "decoder_dims", "smoothing_scales", "linear_scales", "quadratic_scales"):
            if key in values:
                values[key] = tuple(values[key])
        return cls(**values)


CONFIGS: dict[str, ELDConfig] = {
    "eld_paper": ELDConfig(),
    "eld": ELDConfig(
        bidirectional=True,
        mask_input=True,
        rate_input=True,
        residual=True,
        smoothing_scales=(0.5, 1.5, 3.0, 6.0, 12.0),
        linear_scales=(1.5, 3.0, 6.0, 12.0),
        quadratic_scales=(4.0, 8.0, 16.0),
        mix_gain=10.0,
    ),
    "bra": ELDConfig(arch="bra", mask_input=False, residual=False),
    # the window chosen on the validation subjects; R and the blocks are the released checkpoints' (docs/RESULTS.md)
    "smoothnet": ELDConfig(arch="smoothnet", window=64, dropout=0.5),
}


def _mlp(dims: list[int], dropout: float, last_activation: bool) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(dims[:-1], dims[1:], strict=True)):
        layers.append(nn.Linear(a, b))
        if i < len(dims) - 2 or last_activation:
            layers += [nn.ReLU(), nn.Dropout(dropout)]
    return nn.Sequential(*layers)


class LSTNet(nn.Module):
    """Convolution, recurrent and recurrent-skip layers, sequence to sequence."""

    def __init__(self, cfg: ELDConfig, n_features: int):
        super().__init__()
        if cfg.window % cfg.skip:
            raise ValueError(f"window {cfg.window} must be a multiple of skip {cfg.skip}")
        self.cfg = cfg
        self.conv = nn.Conv1d(n_features, cfg.conv_filters, cfg.conv_kernel)
        directions = 2 if cfg.bidirectional else 1
        self.gru = nn.GRU(
            cfg.conv_filters, cfg.rnn_hidden // directions, batch_first=True, bidirectional=cfg.bidirectional
        )
        self.skip_gru = nn.GRU(
            cfg.conv_filters, cfg.skip_hidden // directions, batch_first=True, bidirectional=cfg.bidirectional
        )
        self.dropout = nn.Dropout(cfg.dropout)
        self.out_features = cfg.rnn_hidden + cfg.skip_hidden

    def forward(self, h: torch.Tensor) -> torch.Tensor:  # (batch, frames, features)
        cfg = self.cfg
        k = cfg.conv_kernel - 1
        pad = (k // 2, k - k // 2) if cfg.bidirectional else (k, 0)
        c = nn.functional.pad(h.transpose(1, 2), pad)
        c = self.dropout(torch.relu(self.conv(c))).transpose(1, 2)  # (batch, frames, filters)
        r, _ = self.gru(c)
        batch, frames = c.shape[0], cfg.window  # constant sizes keep the ONNX graph static but for batch
        phases = c.reshape(batch, frames // cfg.skip, cfg.skip, cfg.conv_filters)
        phases = phases.permute(0, 2, 1, 3).reshape(batch * cfg.skip, frames // cfg.skip, cfg.conv_filters)
        s, _ = self.skip_gru(phases)
        s = s.reshape(batch, cfg.skip, frames // cfg.skip, cfg.skip_hidden).permute(0, 2, 1, 3)
        s = s.reshape(batch, frames, cfg.skip_hidden)
        return self.dropout(torch.cat([r, s], dim=-1))


class GaussianBank(nn.Module):
    """Fixed Gaussian smoothing of each channel over time at several widths: the ``tracks``.

    Each track is a pair (sigma in frames, degree). Degree 0 is a plain Gaussian over the
    replicate-padded window. Degree 1 and 2 are Gaussian-weighted local polynomial regression
    (kernel regression): at frame t, a line (or parabola) is fitted to the window's frames with
    weights exp(-(s - t)^2 / 2 sigma^2), |s - t| <= 3 sigma, and its value at t is the output.
    Inside the window degree 1 is the same Gaussian; near the ends it stays exact for straight-line
    motion, where replicate padding makes a moving joint's track lag (at 3 m/s and sigma 6 frames,
    centimetres). Degree 2 keeps peaks, like Savitzky-Golay.

    Smoothing a window of fixed length is one linear map over its frames, so it is applied as a
    (tracks x frames, frames) matrix product: the same numbers as a grouped convolution over the
    replicate-padded window for degree 0, faster in onnxruntime (one GEMM instead of a depthwise
    convolution with 73 taps). The matrix holds no trained weights and is not saved.
    """

    def __init__(
        self,
        scales: tuple[float, ...],
        channels: int,
        frames: int,
        linear_scales: tuple[float, ...] = (),
        quadratic_scales: tuple[float, ...] = (),
    ):
        super().__init__()
        self.tracks = tuple(
            (float(sigma), degree)
            for degree, widths in enumerate((scales, linear_scales, quadratic_scales))
            for sigma in widths
        )
        # the plain Gaussians all have the taps of the widest one, as the bank always had
        self.radius = int(round(3 * max(scales or linear_scales or quadratic_scales)))
        self.channels, self.n_scales, self.frames = channels, len(self.tracks), frames
        self.register_buffer("matrix", self.smoothing_matrix(frames), persistent=False)

    def track_matrix(self, sigma: float, degree: int, frames: int) -> torch.Tensor:
        """(frames, frames): row t holds the weights of the track's output at frame t."""
        radius = self.radius if degree == 0 else int(round(3 * sigma))
        offsets = torch.arange(-radius, radius + 1, dtype=torch.float64)
        kernel = torch.exp(-0.5 * (offsets / sigma) ** 2)
        t = torch.arange(frames)
        if degree == 0:  # replicate padding: tap d of output frame t reads input frame clamp(t + d - radius)
            source = (t[:, None] + torch.arange(len(offsets))[None, :] - radius).clamp(0, frames - 1)
            weights = (kernel / kernel.sum()).expand(frames, len(offsets)).contiguous()
            return torch.zeros(frames, frames, dtype=torch.float64).scatter_add_(1, source, weights)
        d = (t[None, :] - t[:, None]).to(torch.float64)  # (output frame, input frame) offsets
        w = torch.where(d.abs() <= radius, torch.exp(-0.5 * (d / sigma) ** 2), torch.zeros_like(d))
        basis = torch.stack([d**k for k in range(degree + 1)], dim=-1)  # (frames, frames, degree + 1)
        normal = torch.einsum("tsk,ts,tsl->tkl", basis, w, basis)  # weighted least squares, per frame
        e0 = torch.zeros(frames, degree + 1, 1, dtype=torch.float64)
        e0[:, 0] = 1.0
        coefficients = torch.linalg.solve(normal, e0)[..., 0]  # (frames, degree + 1)
        return torch.einsum("tk,tsk,ts->ts", coefficients, basis, w)

    def smoothing_matrix(self, frames: int) -> torch.Tensor:
        """(tracks * frames, frames): row (k, t) holds the weights of track k's output at frame t."""
        rows = [self.track_matrix(sigma, degree, frames) for sigma, degree in self.tracks]
        return torch.cat(rows).to(torch.float32)

    def forward(self, pose: torch.Tensor) -> torch.Tensor:  # (batch, frames, channels)
        b, t, c = pose.shape
        matrix = self.matrix if t == self.frames else self.smoothing_matrix(t).to(pose)
        y = torch.matmul(matrix, pose)  # (batch, tracks * frames, channels)
        return y.reshape(b, self.n_scales, t, c).permute(0, 2, 1, 3)  # (batch, frames, tracks, channels)


class SmoothNetBlock(nn.Module):
    """SmoothNet's residual block: Linear, Dropout, LeakyReLU(0.2), twice, plus the identity."""

    def __init__(self, hidden: int, residual: int, dropout: float):
        super().__init__()
        self.body = nn.Sequential(
            nn.Linear(hidden, residual),
            nn.Dropout(dropout),
            nn.LeakyReLU(0.2),
            nn.Linear(residual, hidden),
            nn.Dropout(dropout),
            nn.LeakyReLU(0.2),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.body(x)


class SmoothNet(nn.Module):
    """SmoothNet (Zeng et al., ECCV 2022): each coordinate's window of T values goes through one MLP
    along time, shared by all coordinates. Input (batch, window, 3*joints), output the same; no mask
    input (gaps are filled linearly before it) and no tanh."""

    def __init__(self, cfg: ELDConfig):
        super().__init__()
        if cfg.mask_input or cfg.rate_input or cfg.n_tracks:
            raise ValueError("smoothnet takes the positions alone")
        self.cfg = cfg
        self.encoder = nn.Sequential(nn.Linear(cfg.window, cfg.smoothnet_hidden), nn.LeakyReLU(0.1))
        self.blocks = nn.Sequential(
            *[
                SmoothNetBlock(cfg.smoothnet_hidden, cfg.smoothnet_residual, cfg.dropout)
                for _ in range(cfg.smoothnet_blocks)
            ]
        )
        self.decoder = nn.Linear(cfg.smoothnet_hidden, cfg.window)

    def for_inference(self) -> SmoothNet:
        import copy

        return copy.deepcopy(self).eval()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        along_time = x.transpose(1, 2)  # (batch, 3J, window)
        return self.decoder(self.blocks(self.encoder(along_time))).transpose(1, 2)


class ELD(nn.Module):
    """Input (batch, window, n_inputs) in model space; output (batch, window, 3*joints) in [-1, 1]."""

    def __init__(self, cfg: ELDConfig):
        super().__init__()
        self.cfg = cfg
        self.bank = (
            GaussianBank(
                cfg.smoothing_scales,
                cfg.n_outputs,
                cfg.window,
                cfg.linear_scales,
                cfg.quadratic_scales,
            )
            if cfg.n_tracks
            else None
        )
        n_features = cfg.n_inputs + cfg.n_residual_inputs * cfg.n_outputs
        extra_out = cfg.n_tracks * cfg.n_joints
        if cfg.arch == "eld":
            self.encoder = _mlp([n_features, *cfg.encoder_dims], cfg.dropout, last_activation=True)
            self.temporal = LSTNet(cfg, cfg.encoder_dims[-1])
            features = self.temporal.out_features
        elif cfg.arch == "bra":
            # BRA-style: per-frame encoder, a bidirectional recurrent layer, per-frame decoder
            self.encoder = _mlp([n_features, *cfg.encoder_dims], cfg.dropout, last_activation=True)
            self.temporal = nn.GRU(cfg.encoder_dims[-1], cfg.bra_hidden // 2, batch_first=True, bidirectional=True)
            features = cfg.bra_hidden
        else:
            raise ValueError(f"unknown arch {cfg.arch!r}")
        self.decoder = _mlp(
            [features, *cfg.decoder_dims, cfg.n_outputs + extra_out], cfg.dropout, last_activation=False
        )
        self.folded_mix = False

    def for_inference(self) -> ELD:
        """The same function, arranged for onnxruntime: the mix's gain folded into the decoder's last
        layer, its logits per joint then track (a softmax over the last axis), and the weights
        spread to the 3 coordinates by a fixed matrix product (onnxruntime broadcasts over a
        trailing axis of 1 element by element, and gathers and softmaxes a middle axis slowly)."""
        import copy

        cfg = self.cfg
        model = copy.deepcopy(self).eval()
        if model.bank is None or model.folded_mix:  # nothing to fold, or folded already
            return model
        last = model.decoder[-1]
        with torch.no_grad():
            logit_rows = torch.arange(cfg.n_tracks * cfg.n_joints).reshape(cfg.n_tracks, cfg.n_joints).T.flatten()
            rows = torch.cat([torch.arange(cfg.n_outputs), cfg.n_outputs + logit_rows])
            gain = torch.ones(len(rows))
            gain[cfg.n_outputs :] = cfg.mix_gain
            last.weight.copy_(last.weight[rows] * gain[:, None])
            last.bias.copy_(last.bias[rows] * gain)
        spread = torch.zeros(cfg.n_joints, cfg.n_outputs)
        spread[torch.arange(cfg.n_outputs) // 3, torch.arange(cfg.n_outputs)] = 1.0
        model.register_buffer("coordinates", spread, persistent=False)
        model.folded_mix = True
        return model

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        cfg = self.cfg
        pose = x[..., : cfg.n_outputs]
        smooth = None
        if self.bank is not None:
            smooth = self.bank(pose)  # (batch, frames, tracks, 3J)
            seen = smooth[:, :, : cfg.n_residual_inputs]
            x = torch.cat([x, (pose.unsqueeze(2) - seen).flatten(2)], dim=-1)
        h = self.encoder(x)
        if self.cfg.arch == "bra":
            h, _ = self.temporal(h)
        else:
            h = self.temporal(h)
        y = self.decoder(h)
        correction = y[..., : cfg.n_outputs]
        if smooth is not None and self.folded_mix:
            b, t = y.shape[:2]
            weights = torch.softmax(y[..., cfg.n_outputs :].reshape(b, t, cfg.n_joints, cfg.n_tracks), dim=-1)
            weights = torch.matmul(weights.transpose(2, 3), self.coordinates)  # (b, t, tracks, 3J)
            return (weights * smooth).sum(dim=2) + correction
        if smooth is not None:  # per frame and joint, a softmax mix of the smoothed tracks
            b, t = y.shape[:2]
            logits = y[..., cfg.n_outputs :].reshape(b, t, cfg.n_tracks, cfg.n_joints, 1)
            if cfg.mix_gain != 1.0:
                logits = logits * cfg.mix_gain
            weights = torch.softmax(logits, dim=2)
            tracks = smooth.reshape(b, t, cfg.n_tracks, cfg.n_joints, 3)
            return (weights * tracks).sum(dim=2).reshape(b, t, -1) + correction
        if cfg.residual:  # a correction to the gap-filled input; a tanh here would squash large poses
            return pose + correction
        return torch.tanh(correction)


def build(cfg: ELDConfig) -> ELD | SmoothNet:
    return SmoothNet(cfg) if cfg.arch == "smoothnet" else ELD(cfg)


def load_weights(model: nn.Module, state_dict: dict) -> None:
    """Load trained weights (strict: a checkpoint of another shape is refused)."""
    model.load_state_dict(state_dict)


__all__ = ["CONFIGS", "ELD", "ELDConfig", "LSTNet", "SmoothNet", "build", "load_weights"]
