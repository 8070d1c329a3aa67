# MAV flights in the EuRoC / ASL layout (NOTES.md 4.4): relative camera rotation of consecutive
# frames, R_21 = R_wc2^T R_wc1 with R_wc = R_wb R_bs. Layout: <root>/<seq>/mav0/cam0/data.csv,
# mav0/cam0/data/*.png, mav0/cam0/sensor.yaml (T_BS), mav0/state_groundtruth_estimate0/data.csv.
defaults:
  - override /model@_global_.model: cnn

name: mav
root: ???                   # folder of sequence folders (or one sequence folder)
# Named splits: {name: [{seq: NAME}, {seq: NAME, frames: [start, end]}, ...]}, frame ranges half-open.
# null: each sequence's first 1 - test_fraction of frames is `train`, the rest `test`.
splits: null
train_split: train
test_splits: [test]         # each reported under its name
val_split: null             # null: the first test split
test_fraction: 0.2
pose_file: state_groundtruth_estimate0/data.csv   # relative to mav0/
match_tolerance_ms: 30.0    # nearest pose timestamp within this; unmatched frames are counted and logged
use_extrinsic: true         # apply cam0 T_BS
image_size: 224             # centre crop
resize: null                # shorter side before the crop; null: round(image_size * 256 / 224)
mean: 0.45
std: 0.25
reverse_pairs: false
batch_size: 32
eval_batch_size: 64
num_workers: 0
cache: true
cache_dir: null             # null: <root>/.rotlearn_cache (or ~/.cache/rotlearn/... if root is read-only)
corrupt_fraction: 0.0
corrupt_boxes: independent  # a rectangle per frame (the authors' code); shared: one for both frames
seed: ${seed}
