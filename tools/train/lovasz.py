"""Lovász-softmax loss for train.py (--lovasz W): a differentiable surrogate of one minus the
Jaccard index (IoU) per class (Berman, Triki, Blaschko, CVPR 2018, "The Lovász-Softmax loss").

Why: the targets are IoUs (HVO mIoU, the hazard model's water IoU) and the weighted
cross-entropy the runs used has stopped moving them (weights/README.md: validation water IoU
0.79-0.80 over the last three hazard runs). Cross-entropy weighs every pixel alike; IoU weighs a
missed pixel of a small class by how much of that class's union it is. The loss is added beside
the cross-entropy, not instead of it: alone it is known to train slowly from scratch and to leave
probabilities uncalibrated (the temperature of `safeuav calibrate` sees to the latter).

Written here (about 30 lines) rather than taken from segmentation_models_pytorch or
pytorch-toolbelt: both pull torchvision and timm, whose wheels pin a torch of their own and would
replace the one the goldens were made with.
"""
import torch


def _jaccard_gradient(fg_sorted):
    """The Lovász extension's weights for a class's pixels sorted by error, largest first: the
    change of 1 - IoU as each pixel in turn is counted wrong."""
    total = fg_sorted.sum()
    intersection = total - fg_sorted.cumsum(0)
    union = total + (1.0 - fg_sorted).cumsum(0)
    jaccard = 1.0 - intersection / union
    jaccard[1:] = jaccard[1:] - jaccard[:-1].clone()
    return jaccard


def lovasz_softmax(logits, labels, ignore=255):
    """Mean over the classes present in the batch of the Lovász hinge of 1 - IoU.

    logits: [N, H, W, C] (channels last, as the nets give them), labels: [N, H, W] int64 with
    `ignore` for pixels left out. The batch is one pool of pixels (the IoU the targets measure is
    over a whole set, not per frame)."""
    probs = logits.softmax(-1).reshape(-1, logits.shape[-1])
    labels = labels.reshape(-1)
    keep = labels != ignore
    probs, labels = probs[keep], labels[keep]
    losses = []
    for c in range(probs.shape[1]):
        fg = (labels == c).float()
        if fg.sum() == 0:
            continue  # a class absent from the batch has no IoU to lose
        errors = (fg - probs[:, c]).abs()
        errors_sorted, order = torch.sort(errors, descending=True)
        losses.append(torch.dot(errors_sorted, _jaccard_gradient(fg[order])))
    if not losses:
        return logits.sum() * 0.0
    return torch.stack(losses).mean()
