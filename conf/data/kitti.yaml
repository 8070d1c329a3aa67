# KITTI odometry (NOTES.md 4.3): relative camera rotation of consecutive frames, R_21 = R_w2^T R_w1.
# Layout: <root>/sequences/NN/image_2/*.png, <root>/sequences/NN/times.txt, <root>/poses/NN.txt.
defaults:
  - override /model@_global_.model: cnn

name: kitti
root: ???                   # the folder holding sequences/ and poses/
test_seq: "00"              # paper: one model per test sequence 00, 02, 05
train_seqs: null            # null: the rest of 00,02,05,06,07,08,09,10; or e.g. ["01","02"]
camera: image_2             # image_2/image_3 colour (6 input channels); image_0/image_1 grey (2)
image_size: 224             # frames resized to image_size x image_size (small, e.g. 64, for CPU runs)
reverse_pairs: true         # also train on every pair reversed (target transposed)
batch_size: 32
eval_batch_size: 64
num_workers: 0
cache: true                 # decode PNGs once into a memory-mapped .npy per sequence
cache_dir: null             # null: <root>/.rotlearn_cache (or ~/.cache/rotlearn/... if root is read-only)
corrupt_fraction: 0.0       # OOD study: random erasing on this last fraction of the test pairs
corrupt_boxes: independent  # a rectangle per frame (the authors' code); shared: one for both frames
val_stride: 1               # validation: every val_stride-th (clean) test pair
mean: 0.0                   # input (x / 255 - mean) / std; paper: x / 255. The corruption erases to 0
std: 1.0                    # after this, i.e. to intensity `mean` (0: black)
seed: ${seed}
