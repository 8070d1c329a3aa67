# Every method that applies to the checkpoint and data (dt and entropy for rep=A, ae for image data), compared
# on one risk-coverage plot. Per-method options as in dt.yaml and ae.yaml.
name: all
q: null                    # null: each method's own default (dt 0.75, ae 1.0)
dt: {q: 0.75}
entropy: {q: 0.75}
ae: {q: 1.0, ckpt_path: null, epochs: 10, lr: 1.0e-3, widths: [32, 64, 128, 256], share_dir: null}
