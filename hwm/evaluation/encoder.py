"""``hwm eval encoder``: masked-patch reconstruction error and a PNG of reconstructions."""

from __future__ import annotations

from pathlib import Path

import torch

from hwm.errors import HwmError
from hwm.fileio import atomic_path
from hwm.models.encoder.modeling_encoder import _LEGACY, MaskedPatchAutoencoder, _model_folder, patchify
from hwm.models.io import load_parts, load_weights


def evaluate_encoder(run: str | Path, dataset: str | Path, episodes: int = 5) -> str:
    from hwm.models.encoder.configuration_encoder import CLASSES, EncoderConfig
    from hwm.training.encoder import load_frames

    run = Path(run)
    ckpts = sorted(run.glob("checkpoints/step-*/trainer_state.json"))
    if not ckpts:
        raise HwmError(f"{run} has no training checkpoints (the decoder lives there)")
    parts, _ = load_parts(_model_folder(run), EncoderConfig.type, CLASSES, legacy=_LEGACY)
    model = MaskedPatchAutoencoder(parts["model"], parts["training"])
    load_weights(ckpts[-1].parent, model)
    model.eval()
    frames = load_frames([dataset], frame_stride=5, max_episodes=episodes)
    with torch.no_grad():
        _, m = model.loss(frames, generator=torch.Generator().manual_seed(0))
        x = model.encoder.preprocess(frames[:6])
        recon = model.decoder(model.encoder.forward_pixels(x).tokens)
    p, g = model.encoder.patch_size, model.encoder.image_size // model.encoder.patch_size
    img = recon.reshape(-1, g, g, p, p, 3).permute(0, 5, 1, 3, 2, 4).reshape(-1, 3, g * p, g * p)
    assert patchify(img, p).shape == recon.shape
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 6, figsize=(12, 4.2))
    for i in range(6):
        axes[0, i].imshow(((x[i] + 1) / 2).clamp(0, 1).permute(1, 2, 0).numpy())
        axes[1, i].imshow(((img[i] + 1) / 2).clamp(0, 1).permute(1, 2, 0).numpy())
        axes[0, i].axis("off")
        axes[1, i].axis("off")
    axes[0, 0].set_title("input")
    axes[1, 0].set_title("reconstruction (unmasked)")
    fig.tight_layout()
    png = run / "reconstructions.png"
    with atomic_path(png) as tmp:
        fig.savefig(tmp, dpi=90)
    plt.close(fig)
    return (f"{len(frames)} frames: masked-patch MSE {float(m['recon_masked']):.4f}, all patches "
            f"{float(m['recon_all']):.4f} (pixels in [-1, 1]); {png}")
