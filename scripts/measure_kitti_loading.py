"""Pairs per second of KITTI loading, decoding PNGs and from the frame cache.

    python scripts/measure_kitti_loading.py <kitti root> [--seq 00] [--image-size 224] [--pairs 200]
"""
import argparse

from rotlearn.data.kitti import measure_loading

if __name__ == "__main__":
    p = argparse.ArgumentParser(description="Measure KITTI pair loading with and without the frame cache.")
    p.add_argument("root")
    p.add_argument("--seq", default="00")
    p.add_argument("--image-size", type=int, default=224)
    p.add_argument("--camera", default="image_2")
    p.add_argument("--pairs", type=int, default=200)
    a = p.parse_args()
    r = measure_loading(a.root, a.seq, a.image_size, a.camera, a.pairs)
    print(f"{r['pairs']} pairs at {r['image_size']}px ({a.camera}): {r['pairs_per_s_uncached']:.0f} pairs/s decoding "
          f"images, {r['pairs_per_s_cached']:.0f} pairs/s from the cache (built in {r['cache_build_s']:.2f} s)")
