# ShapeNet point clouds (NOTES.md 4.2): the Zhou et al. 2019 benchmark (<root>/points, <root>/points_test,
# text x y z per line), or ShapeNetCore meshes / a folder of .obj/.off/.ply sampled with trimesh.
name: shapenet
root: ???
n_points: null              # null: the first half of each cloud's points (the authors'); or a fixed count
rotations_per_batch: 10     # one random training cloud rotated by this many rotations Exp(a), a ~ N(0, I)
batches_per_epoch: 200
test_rotations: 100         # per held-out cloud
val_rotations: 10           # validation: this many rotations of each of the first n_val_clouds held-out clouds
n_val_clouds: 50            # null: all held-out clouds
eval_batch_size: 50         # most rotations (of one cloud) per validation/test batch
mesh_points: 2500           # meshes only: surface samples per mesh (cached)
normalize_meshes: true      # single mesh files: centre, unit bounding-box diagonal
test_fraction: 0.15         # meshes only: held-out fraction (split by a hash of the path)
cache: true
cache_dir: null             # null: <root>/.rotlearn_cache (or ~/.cache/rotlearn/... if root is read-only)
seed: ${seed}
