# Data settings of the pose-prior refiner (rumpl train-prior --config config/train_prior.yaml):
# Sizes: see rumpl_ros/model/config.py presets. Units: metres; steps are optimiser steps.
model: default          # D=128, H=4, VFT 1 block, PFT 3 blocks (real time on a CPU)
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
# Detector-dependent bone lengths (docs/motion-data.md): where a 2D detector puts the hips,
# shoulders, wrists and nose differs from the mocap joint centres (measured on the real
# Pose2Sim recording against the CMU pool: hip width 21.5 vs 15.1 cm, forearm 25.7 vs
# 19.7 cm, shoulder width 33.2 vs 36.7 cm, nose-shoulder 30.0 vs 25.3 cm), so the refiner
# is shown a much wider range of these bones: (bone, sigma of log factor, clip).
augment_options:
  bone_overrides:
    - [pelvis, 0.18, 1.6]
    - [shoulders, 0.08, 1.35]
    - [left_forearm, 0.12, 1.45]
    - [right_forearm, 0.12, 1.45]
    - [neck, 0.12, 1.45]
