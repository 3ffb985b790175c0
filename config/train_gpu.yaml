# The default model trained on a GPU machine (scripts/device_train.sh): same network as
# config/train_default.yaml (real time on a CPU), far more data: batch 1024, 16 CPU cores
# generating batches. Pose pools come from a file (the GPU machine has no CMU data):
#   rumpl train --config config/train_gpu.yaml --export-poses .gpu/pools.npz
model: default
steps: 20000
batch_size: 1024
lr: 0.001               # AdamW peak, linear warm-up then cosine decay
weight_decay: 0.01
warmup_steps: 500
grad_clip: 1.0
views: [1, 5]
view_weights: [0.3, 2.0, 1.5, 1.0, 1.0]
eval_every: 1000
val_samples: 1024
val_views: [2, 3, 5]
seed: 0
threads: 2
data_workers: 14
target_fps: 30
augment: true
data_root: null
cache_dir: .cache/motion
device: auto
poses_file: .gpu/pools.npz
max_minutes: 8.0        # the device tool's 10-minute command limit, minus start-up and export
