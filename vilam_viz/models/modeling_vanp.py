"""VANP (Nazeri et al., IROS 2024): ResNet frame encoder + visual-history Transformer, and its maps."""

# Follows github.com/mhnazeri/VANP `model/pretext_model.py` and `model/autoencoder.py`. Submodule
# names equal the keys of VANP's checkpoints (`visual_encoder`, `img_compressor`,
# `transformer_encoder`, `action_encoder`, `action_compressor`) so its `.pth` state dicts load
# unchanged. Additions: `map_head` (history-conditioned channel weights, zero-initialised so the
# history map starts equal to VANP's map), `motion_head` (the student's spatial history path, only
# for `attention: motion`), `detail_head` (the opt-in layer3 read-out of a motion student,
# `detail_layer: layer3`) and normalisation buffers.
#
# Inputs are RGB float images in [0, 1], (B, 3, H, W) at `config.image_size`; the model applies the
# ImageNet normalisation VANP's dataloader applies.

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from vilam_viz.errors import ModelError
from vilam_viz.models.attention import channel_mean_map, normalize_maps
from vilam_viz.models.configuration_vanp import VanpConfig
from vilam_viz.models.resnet import ResNet


class PositionalEncoding(nn.Module):
    """Learned positional encoding added to the token sequence (VANP's `PositionalEncoding`)."""

    def __init__(self, d_model: int, max_len: int) -> None:
        super().__init__()
        self.positional_encoding = nn.Parameter(torch.randn(1, max_len, d_model))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, T, d_model) plus the learned positional encoding."""
        return x + self.positional_encoding


class EncoderLayer(nn.Module):
    """Norm-first Transformer encoder layer with `nn.TransformerEncoderLayer`'s parameter names.

    Written out because torch's layer takes a fused "fast path" in eval mode that reads
    `linear1.weight`, `self_attn.in_proj_weight`, ... directly and so silently skips LoRA
    adapters wrapped around those modules (measured with peft 0.22: the unmerged student then
    computes the teacher's output). This forward always calls the submodules.
    """

    def __init__(self, d_model: int, nhead: int, dim_feedforward: int, dropout: float) -> None:
        super().__init__()
        self.self_attn = nn.MultiheadAttention(d_model, nhead, dropout=dropout, batch_first=True)
        self.linear1 = nn.Linear(d_model, dim_feedforward)
        self.dropout = nn.Dropout(dropout)
        self.linear2 = nn.Linear(dim_feedforward, d_model)
        self.norm1 = nn.LayerNorm(d_model, eps=1e-5)
        self.norm2 = nn.LayerNorm(d_model, eps=1e-5)
        self.dropout1 = nn.Dropout(dropout)
        self.dropout2 = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """One norm-first Transformer encoder layer: (B, T, d_model) -> (B, T, d_model)."""
        h = self.norm1(x)
        x = x + self.dropout1(self.self_attn(h, h, h, need_weights=False)[0])
        h = self.norm2(x)
        return x + self.dropout2(self.linear2(self.dropout(F.gelu(self.linear1(h)))))


class TransformerEncoder(nn.Module):
    """A stack of `EncoderLayer`s keyed `layers.N.*` like `nn.TransformerEncoder` (no final norm)."""

    def __init__(
        self, d_model: int, nhead: int, dim_feedforward: int, num_layers: int, dropout: float
    ) -> None:
        super().__init__()
        self.layers = nn.ModuleList(
            EncoderLayer(d_model, nhead, dim_feedforward, dropout) for _ in range(num_layers)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """The layers in turn: (B, T, d_model) -> (B, T, d_model)."""
        for layer in self.layers:
            x = layer(x)
        return x


class PatchEmbedding(nn.Module):
    """Per-step Linear + LayerNorm embedding of future actions (VANP's `PatchEmbedding`)."""

    def __init__(self, d_model: int, n_action: int) -> None:
        super().__init__()
        self.linear = nn.Linear(n_action, d_model)
        self.ln = nn.LayerNorm(d_model)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, T, A) actions -> (B, T, d_model) tokens."""
        return self.ln(self.linear(x))  # (B, T, A) -> (B, T, d_model); VANP loops over T


class RegressionHead(nn.Module):
    """VANP's action reconstruction head (saved in its checkpoints, unused by the pretext loss)."""

    def __init__(self, d_model: int, d_hidden: int, n_out: int) -> None:
        super().__init__()
        self.linear1 = nn.Linear(d_model, d_hidden)
        self.activation = nn.LeakyReLU()
        self.linear2 = nn.Linear(d_hidden, n_out)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Two linear layers with the activation between them."""
        return self.linear2(self.activation(self.linear1(x)))


class ActionEncoder(nn.Module):
    """VANP's future-action Transformer: [CLS, T action tokens, registers] -> LayerNorm(CLS)."""

    def __init__(self, config: VanpConfig) -> None:
        super().__init__()
        a = config.action
        self.d_model = a.d_model
        self.transformer_encoder = TransformerEncoder(
            a.d_model, a.nhead, a.dim_feedforward, a.num_layers, a.dropout
        )
        self.patch_embedding = PatchEmbedding(a.d_model, a.action_size)
        self.positional_encoding = PositionalEncoding(a.d_model, a.pred_len + 1 + a.n_registers)
        self.regression_head = RegressionHead(
            a.d_model, a.dim_feedforward, a.pred_len * a.action_size
        )
        self.cls_token_emb = nn.Parameter(torch.randn(1, 1, a.d_model))
        self.reg_token_emb = nn.Parameter(torch.randn(1, a.n_registers, a.d_model))
        self.ln = nn.LayerNorm([a.d_model])

    def forward(self, actions: torch.Tensor) -> torch.Tensor:
        """(B, T, A) future positions -> (B, d_model) action embedding."""
        b = actions.shape[0]
        x = self.patch_embedding(actions)  # (B, T, d)
        x = torch.cat(
            [self.cls_token_emb.expand(b, -1, -1), x, self.reg_token_emb.expand(b, -1, -1)], dim=1
        )  # (B, 1 + T + R, d)
        x = self.transformer_encoder(self.positional_encoding(x))
        return self.ln(x[:, 0])


class Projector(nn.Module):
    """VANP's VICReg projector: (Linear-BN-ReLU) × 2 -> Linear, shared by all three branches."""

    def __init__(self, in_dim: int, hidden_dim: int, out_dim: int) -> None:
        super().__init__()
        self.layer1 = nn.Sequential(
            nn.Linear(in_dim, hidden_dim, bias=False),
            nn.BatchNorm1d(hidden_dim),
            nn.ReLU(inplace=True),
        )
        self.layer2 = nn.Sequential(
            nn.Linear(hidden_dim, hidden_dim, bias=False),
            nn.BatchNorm1d(hidden_dim),
            nn.ReLU(inplace=True),
        )
        self.layer3 = nn.Sequential(nn.Linear(hidden_dim, out_dim, bias=False))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """The three projector layers: embedding -> VICReg space."""
        return self.layer3(self.layer2(self.layer1(x)))


class MotionHead(nn.Module):
    """The student's spatial history path: each layer4 location of the newest frame attends to
    every location of the n history frames (learned frame and location embeddings), and a
    zero-initialised linear read-out adds `upscale`² values per location (a sub-grid, as a pixel
    shuffle lays them out) to the history map upsampled to that finer grid; see `motion_map`."""

    # Why: the pooled CLS alone could not make the map depend on the history (cos 0.9999 between
    # maps from the real history and from the current frame repeated), and a 4×4 layer4 grid at
    # 98×126 is too coarse to mark a curb apart from the way round it (docs/distillation.md).

    def __init__(
        self, channels: int, obs_len: int, locations: int, dim: int = 32, upscale: int = 1
    ) -> None:
        super().__init__()
        self.dim = dim
        self.upscale = upscale
        self.q = nn.Linear(channels, dim)
        self.k = nn.Linear(channels, dim)
        self.v = nn.Linear(channels, dim)
        self.frame_pos = nn.Parameter(0.02 * torch.randn(obs_len, dim))
        self.loc_pos = nn.Parameter(0.02 * torch.randn(locations, dim))
        self.out = nn.Sequential(
            nn.Linear(2 * dim, dim), nn.GELU(), nn.Linear(dim, upscale * upscale)
        )
        last = self.out[2]
        assert isinstance(last, nn.Linear)
        nn.init.zeros_(last.weight)  # the map starts equal to the history map
        nn.init.zeros_(last.bias)

    def forward(self, feats: torch.Tensor) -> torch.Tensor:
        """(B, n, C, h, w) layer4 features of the history, oldest first -> (B, h·s, w·s) residual
        (s = `upscale`; location (i, j)'s s×s values fill the finer grid's block (i, j))."""
        b, h, w = feats.shape[0], feats.shape[3], feats.shape[4]
        tok = feats.flatten(3).transpose(2, 3)  # (B, n, hw, C)
        pos = self.frame_pos[None, :, None] + self.loc_pos[None, None]  # (1, n, hw, d)
        k = (self.k(tok) + pos).flatten(1, 2)  # (B, n*hw, d)
        v = (self.v(tok) + pos).flatten(1, 2)  # (B, n*hw, d)
        q = self.q(tok[:, -1]) + self.loc_pos[None]  # (B, hw, d) the newest frame
        att = torch.softmax(q @ k.transpose(1, 2) / self.dim**0.5, dim=-1)  # (B, hw, n*hw)
        ctx = att @ v  # (B, hw, d)
        r = self.out(torch.cat([ctx, ctx - v[:, -h * w :]], dim=-1))  # (B, hw, s*s)
        s = self.upscale
        return r.view(b, h, w, s, s).permute(0, 1, 3, 2, 4).reshape(b, h * s, w * s)


class DetailHead(nn.Module):
    """The opt-in finer read-out of a 'motion' student (`detail_layer: layer3`): a 3×3 conv
    C3 -> `hidden`, ReLU, 1×1 conv -> 1 over the newest frame's layer3 output (7×8 at 98×126),
    its last layer zero-initialised so the map starts as it would be without the head."""

    # Why: layer4's 4×4 grid (8×8 with motion_upscale 2) cannot mark a curb across the path apart
    # from the way round it; layer3 has about twice its resolution and is already computed.

    def __init__(self, channels: int, hidden: int = 16) -> None:
        super().__init__()
        self.conv = nn.Conv2d(channels, hidden, kernel_size=3, padding=1)
        self.relu = nn.ReLU()
        self.out = nn.Conv2d(hidden, 1, kernel_size=1)
        nn.init.zeros_(self.out.weight)  # the map starts equal to the head-less one
        assert self.out.bias is not None
        nn.init.zeros_(self.out.bias)

    def forward(self, layer3: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
        """(B, C3, h3, w3) layer3 output of the newest frame -> (B, H, W) residual, resampled
        bilinearly with half-pixel centres (align_corners=False) onto the `size` = (H, W) grid."""
        r = self.out(self.relu(self.conv(layer3)))  # (B, 1, h3, w3)
        return F.interpolate(r.float(), size=size, mode="bilinear", align_corners=False)[:, 0]


@dataclass(frozen=True)
class AttentionMaps:
    """Maps for the newest frame of each sequence, float32 (B, h, w) in [0, 1], and the CLS."""

    vanp: torch.Tensor
    history: torch.Tensor
    cls: torch.Tensor  # (B, feature_size) history embedding
    motion: torch.Tensor | None = None  # the spatial-history map (students with a MotionHead)

    def select(self, kind: str) -> torch.Tensor:
        """The maps of `kind`: 'vanp', 'history' or 'motion' (motion students only)."""
        if kind == "vanp":
            return self.vanp
        if kind == "history":
            return self.history
        if kind == "motion":
            if self.motion is None:
                raise ModelError("this model has no motion head (attention: motion students only)")
            return self.motion
        raise ModelError(f"unknown attention map {kind!r}; choose 'vanp', 'history' or 'motion'")


@dataclass(frozen=True)
class PretextOutput:
    """Projected embeddings of the three VICReg branches, each (B, projector.out_dim)."""

    history_z: torch.Tensor
    goal_z: torch.Tensor
    action_z: torch.Tensor


def native_map_size(config: VanpConfig) -> tuple[int, int]:
    """(h, w) of layer4's output for the configured input (98×126 -> 4×4), by conv arithmetic."""

    def down(n: int, k: int, s: int, p: int) -> int:
        return (n + 2 * p - k) // s + 1

    h, w = config.image_size
    h, w = down(h, 7, 2, 3), down(w, 7, 2, 3)  # conv1
    h, w = down(h, 3, 2, 1), down(w, 3, 2, 1)  # maxpool
    for _ in range(3):  # layer2..layer4 start with a stride-2 convolution
        h, w = down(h, 3, 2, 1), down(w, 3, 2, 1)
    return h, w


def map_size(config: VanpConfig, kind: str | None = None) -> tuple[int, int]:
    """(h, w) of the `kind` map (default: the configured one): layer4's grid, times
    `motion_upscale` for the 'motion' map."""
    h, w = native_map_size(config)
    s = config.motion_upscale if (kind or config.attention) == "motion" else 1
    return h * s, w * s


class VanpModel(nn.Module):
    """VANP's pretext model plus map extraction; the teacher, and the base of the student."""

    pixel_mean: torch.Tensor
    pixel_std: torch.Tensor

    def __init__(self, config: VanpConfig) -> None:
        super().__init__()
        self.cfg = config  # not `config`: peft reads `model.config` as a transformers config
        gen_state = torch.random.get_rng_state()
        torch.manual_seed(config.seed)  # reproducible init, also for what a VANP file lacks
        try:
            b, h, d = config.backbone, config.history, config.feature_size
            self.visual_encoder = ResNet(b.depth, b.width, None, b.zero_init_residual)
            c = self.visual_encoder.out_channels
            self.img_compressor = nn.Sequential(nn.Linear(c, d), nn.LeakyReLU())
            self.transformer_encoder = TransformerEncoder(
                d, h.nhead, h.dim_feedforward, h.num_layers, h.dropout
            )
            self.positional_encoding = PositionalEncoding(d, config.obs_len + 1 + h.n_registers)
            self.ctx_token_emb = nn.Parameter(torch.randn(1, 1, d))
            self.reg_token_emb = nn.Parameter(torch.randn(1, h.n_registers, d))
            self.action_encoder = ActionEncoder(config)
            self.action_compressor = nn.Sequential(
                nn.Linear(config.action.d_model, d), nn.LeakyReLU()
            )
            self.projector = Projector(d, config.projector.hidden_dim, config.projector.out_dim)
            self.map_head = nn.Linear(d, c)
            nn.init.zeros_(
                self.map_head.weight
            )  # 2·sigmoid(0) = 1: every channel weight starts at 1
            nn.init.zeros_(self.map_head.bias)
            self.motion_head: MotionHead | None = None
            self.detail_head: DetailHead | None = None
            if config.attention == "motion":  # a saved motion student (merged) carries its head
                self.add_motion_head()
            if config.detail_layer is not None:  # ... and its layer3 read-out
                self.add_detail_head()
        finally:
            torch.random.set_rng_state(gen_state)
        mean = torch.tensor(config.mean, dtype=torch.float32).view(1, 3, 1, 1)
        std = torch.tensor(config.std, dtype=torch.float32).view(1, 3, 1, 1)
        self.register_buffer("pixel_mean", mean, persistent=False)
        self.register_buffer("pixel_std", std, persistent=False)

    @property
    def feature_channels(self) -> int:
        """Channels of layer4's output (2048 for ResNet-50)."""
        return self.visual_encoder.out_channels

    def normalize(self, images: torch.Tensor) -> torch.Tensor:
        """RGB in [0, 1] -> ImageNet-normalised network input (VANP's `transforms.Normalize`)."""
        return (images - self.pixel_mean.to(images.dtype)) / self.pixel_std.to(images.dtype)

    def frame_features(self, images: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) RGB in [0, 1] -> layer4 output (B, C, h, w)."""
        return self.visual_encoder.forward_features(self.normalize(images))

    def embed(self, features: torch.Tensor) -> torch.Tensor:
        """layer4 output (B, C, h, w) -> frame embedding (B, feature_size): pool, compress."""
        return self.img_compressor(self.visual_encoder.pool(features))

    def encode_history(self, embeddings: torch.Tensor) -> torch.Tensor:
        """(B, n, feature_size) frame embeddings, oldest first -> CLS output (B, feature_size)."""
        b, n, _ = embeddings.shape
        if n != self.cfg.obs_len:
            raise ModelError(
                f"history has {n} frames, the model expects obs_len={self.cfg.obs_len}"
            )
        tokens = torch.cat(
            [
                self.ctx_token_emb.expand(b, -1, -1),
                embeddings,
                self.reg_token_emb.expand(b, -1, -1),
            ],
            dim=1,
        )  # (B, 1 + n + R, d)
        return self.transformer_encoder(self.positional_encoding(tokens))[:, 0]

    def channel_weights(self, cls: torch.Tensor) -> torch.Tensor:
        """History-conditioned channel weights in (0, 2), exactly 1 at initialisation: (B, C)."""
        return 2.0 * torch.sigmoid(self.map_head(cls))

    def vanp_map(self, features: torch.Tensor) -> torch.Tensor:
        """VANP's map: channel mean of layer4's output, min-max normalised: (B, h, w) float32."""
        return normalize_maps(channel_mean_map(features))

    def history_map(self, features: torch.Tensor, cls: torch.Tensor) -> torch.Tensor:
        """Channel mean of layer4's output weighted by `channel_weights(cls)`: (B, h, w) float32."""
        return normalize_maps(channel_mean_map(features, self.channel_weights(cls)))

    def add_motion_head(self, dim: int = 32) -> MotionHead:
        """Attach a (zero-output) MotionHead, seeded by `cfg.seed`, for the 'motion' map."""
        h, w = native_map_size(self.cfg)
        gen_state = torch.random.get_rng_state()
        torch.manual_seed(self.cfg.seed + 1)
        try:
            self.motion_head = MotionHead(
                self.feature_channels, self.cfg.obs_len, h * w, dim, self.cfg.motion_upscale
            )
        finally:
            torch.random.set_rng_state(gen_state)
        return self.motion_head

    def add_detail_head(self, hidden: int = 16) -> DetailHead:
        """Attach a (zero-output) DetailHead on layer3, seeded by `cfg.seed`, to the motion map."""
        if self.cfg.attention != "motion":
            raise ModelError(
                f"detail_layer {self.cfg.detail_layer!r} needs attention 'motion' "
                f"(got {self.cfg.attention!r})"
            )
        gen_state = torch.random.get_rng_state()
        torch.manual_seed(self.cfg.seed + 2)
        try:
            self.detail_head = DetailHead(self.visual_encoder.layer3_channels, hidden)
        finally:
            torch.random.set_rng_state(gen_state)
        return self.detail_head

    def motion_map(
        self, history_feats: torch.Tensor, cls: torch.Tensor, detail: torch.Tensor | None = None
    ) -> torch.Tensor:
        """History map of the newest frame (bilinearly upsampled to the head's finer grid when
        `motion_upscale` > 1) plus the MotionHead's residual over all n frames' features
        (B, n, C, h, w) [plus the DetailHead's residual from the newest frame's layer3 output
        `detail` (B, C3, h3, w3), needed exactly when the model has one], min-max normalised:
        (B, h·s, w·s) float32."""
        if self.motion_head is None:
            raise ModelError("this model has no motion head (attention: motion students only)")
        newest = history_feats[:, -1]
        base = channel_mean_map(newest, self.channel_weights(cls)).float()
        s = self.motion_head.upscale
        if s > 1:  # half-pixel centres, as the planner's lookup and resize_map align them
            base = F.interpolate(
                base[:, None], scale_factor=s, mode="bilinear", align_corners=False
            )[:, 0]
        raw = base + self.motion_head(history_feats).float()
        if self.detail_head is not None:
            if detail is None:
                raise ModelError("this model's detail head needs the newest frame's layer3 output")
            raw = raw + self.detail_head(detail, (raw.shape[1], raw.shape[2]))
        return normalize_maps(raw)

    def maps_from_features(
        self, feats: torch.Tensor, detail: torch.Tensor | None = None
    ) -> AttentionMaps:
        """Maps from layer4 features (B, m, C, h, w) of the history (m = obs_len) or of the newest
        frame only (m = 1, the ablation: its embedding and features repeated n times); `detail`:
        the newest frame's layer3 output (B, C3, h3, w3), for a model with a DetailHead."""
        b, m = feats.shape[:2]
        n = self.cfg.obs_len
        emb = self.embed(feats.flatten(0, 1)).view(b, m, -1).expand(b, n, -1)  # (B, n, d)
        cls = self.encode_history(emb)
        newest = feats[:, -1]  # (B, C, h, w)
        motion = None
        if self.motion_head is not None:
            motion = self.motion_map(feats.expand(b, n, *feats.shape[2:]), cls, detail)
        return AttentionMaps(self.vanp_map(newest), self.history_map(newest, cls), cls, motion)

    def attention_maps(self, frames: torch.Tensor) -> AttentionMaps:
        """(B, n, 3, H, W) image histories, oldest first -> maps of the newest frame and the CLS."""
        b = frames.shape[0]
        if not self.cfg.use_history:  # the ablation: only the newest frame, repeated n times
            frames = frames[:, -1:]
        m = frames.shape[1]
        if self.detail_head is None:
            feats = self.frame_features(frames.flatten(0, 1))  # (B*m, C, h, w)
            return self.maps_from_features(feats.view(b, m, *feats.shape[1:]))
        l3, feats = self.visual_encoder.forward_layers34(self.normalize(frames.flatten(0, 1)))
        newest3 = l3.view(b, m, *l3.shape[1:])[:, -1]  # (B, C3, h3, w3)
        return self.maps_from_features(feats.view(b, m, *feats.shape[1:]), newest3)

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        """(B, n, 3, H, W) -> the configured default map (B, h, w)."""
        return self.attention_maps(frames).select(self.cfg.attention)

    def pretext(
        self, past: torch.Tensor, goal: torch.Tensor, actions: torch.Tensor
    ) -> PretextOutput:
        """VANP's pretext forward: past (B, n, 3, H, W), goal (B, 3, H, W), actions (B, T, A)."""
        b, n = past.shape[:2]
        feats = self.frame_features(torch.cat([past.flatten(0, 1), goal], dim=0))  # (B*n + B, ...)
        emb = self.embed(feats)  # (B*n + B, d)
        cls = self.encode_history(emb[: b * n].view(b, n, -1))
        goal_emb = emb[b * n :]
        action_emb = self.action_compressor(self.action_encoder(actions))
        return PretextOutput(
            self.projector(cls), self.projector(goal_emb), self.projector(action_emb)
        )
