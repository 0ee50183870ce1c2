"""The kind-agnostic core: status codes and options, angles, polynomial fits, the interior
point's rules, candidate selection, lane compaction, the fallback pass, table files.

Nothing here imports `coin_jax.planar`, `coin_jax.spatial` or anything above them.
"""
