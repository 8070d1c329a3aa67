# Autoencoder baseline: keep samples whose L1 reconstruction error of the first image is below the
# q-quantile (default the maximum) of the training errors. Image data only; any representation.
name: ae
q: 1.0
ckpt_path: null            # from `python train.py task=autoencoder ...`; null: train on demand
epochs: 10
lr: 1.0e-3
widths: [32, 64, 128, 256]
share_dir: null            # keep on-demand autoencoders here and reuse them for the same training set
