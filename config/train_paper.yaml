# The paper's model size (D=256, H=8, L=12 + 12) and recipe (Adam lr 1e-4, batch 32).
# Far too slow for real time on a CPU; for GPU training and comparisons.
model: paper
steps: 200000
batch_size: 32
lr: 0.0001
weight_decay: 0.0
warmup_steps: 1000
grad_clip: 1.0
views: [2, 5]
view_weights: null
eval_every: 2000
val_samples: 1024
val_views: [2, 3, 5]
seed: 0
threads: 2
target_fps: 30
augment: true
data_root: null
cache_dir: .cache/motion
