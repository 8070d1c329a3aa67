# @package _global_
# rotlearn's uncertainty recipe for image pairs (docs/uncertainty.md, "Which score to trust"): a score that
# ranks the errors on scenes the training did not see. Chosen on validation data from a scene the training did
# not see (a panorama of scikit-image's cell.png), never on the test scenes (docs/results.md, "Uncertainty on
# scenes nobody tuned for"):
# - the network: experiment=belief_kitti_demo's (A's 10 linear parameters trained by the Haar-normalised NLL
#   alone, Adam lr 2e-3, 10 epochs, kitti_demo's narrow CNN at 64 px). On the validation scene its DT
#   E-AURC was 0.024-0.033 deg against 0.265 for experiment=kitti_demo (A + chordal) and its error 0.35 deg
#   against 0.85 (96 px: 0.38 deg at 1.8x the time);
# - the score: the rule any(dt, swap): reject a pair when DT (tr(Lambda) of that belief) or the frame-swap
#   disagreement (ood=swap: one more forward pass) rejects it. On the validation scene over 4 seeds its clean
#   Spearman(score, error) was 0.45-0.69 (mean 0.55; DT alone 0.22-0.55, mean 0.36), its E-AURC 0.028 deg
#   (DT 0.036) and its AUROC on erased pairs 0.86 (DT 0.87); an ensemble of 4 was no better (K = 4: Spearman
#   0.47, E-AURC 0.020, AUROC 0.85 on seed 0) at 4x the training. Each member at its 0.85-quantile, so that
#   about 75 % of a new scene's clean pairs are kept (0.85^2 = 0.72 for independent members, 0.85 for equal);
# - the thresholds and the belief's temperature fitted on the validation sequence 10, of another scene than
#   the training sequences (data.ood_fit_split=val, calibrate=temperature): fitted on the training pairs, DT
#   kept 0-25 % of a new scene's clean pairs;
# - the test sequence 00 with its second half erased (severity 3), every alternative score beside the rule.
#   python scripts/make_demo_data.py --out demo_pano/motorcycle --panorama mosaic --trajectory car \
#     --panorama-vfov 16 --exposure-drift 0.2 --motion-blur 0.5 --frames 1200 \
#     --val-panorama <skimage>/data/cell.png --test-panorama <skimage>/data/motorcycle_left.png
#   python train.py experiment=kitti_uncertainty        (data.root=... for your own KITTI-layout data)
defaults:
  - belief_kitti_demo
  - override /ood: all

task_name: kitti_uncertainty
data:
  root: demo_pano/motorcycle/kitti
  val_seq: "10"
  ood_fit_split: val
  corrupt_fraction: 0.5
ood:
  methods: [any, dt, entropy, dt_band, sharpness, swap]
  any:
    methods: [dt, swap]
    q: 0.85
