# Training config of the shipped default model (rumpl train --config config/train_default.yaml).
# Sizes: see rumpl_ros/model/config.py presets. Units: metres; steps are optimiser steps.
model: small            # D=64, H=4, VFT 1 block, PFT 2 blocks: the shipped transformer
                        # (why this size: docs/experiments/2026-12-13-transformer-size.md)
steps: 7000
batch_size: 256
lr: 0.0007              # AdamW peak, linear warm-up then cosine decay
weight_decay: 0.01
warmup_steps: 300
grad_clip: 1.0
views: [1, 5]           # views per sample, drawn per batch
view_weights: [0.3, 2.0, 1.5, 1.0, 1.0]
eval_every: 250
val_samples: 1024
val_views: [2, 3, 5]
seed: 0
threads: 1               # torch threads; the other core generates batches
data_workers: 1
target_fps: 30
augment: true
data_root: null         # null: $RUMPL_SHARED_DATA/cmu_mocap or ../shared/data/cmu_mocap
cache_dir: .cache/motion
