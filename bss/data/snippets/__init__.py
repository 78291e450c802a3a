"""The prepared-snippet format shared by the synthetic worlds and every real adapter, and its torch Dataset.

Modules: `layout` (the format: manifest, shard datasets, each storage's encoding, checksums), `writers`
(write_prepared and its worker processes), `readers` (PreparedSplit, SnippetDataset, FrameMaps), `augment`
(scale_crop, mirror). Import the names below from here.

Layout of a prepared folder (format_version 3)::

    manifest.json            source, dataset, classes, resolution, splits (count, kind, frames, shards, fields)
    <split>_<k:03d>.h5       one HDF5 shard per split per <= shard_size items, datasets (N = items in shard):
        images      (N, T, H, W, 3) uint8 RGB      chunk = one item, so one item is read without the shard
                    or (N, T) encoded bytes        one PNG or JPEG per frame (storage png, jpeg)
        intrinsics  (N, 3, 3) float32              for (H, W)
        poses       (N, T, 4, 4) float32           camera-to-world, when known
        depth       (N, T, Hd, Wd) float32 metres  0 = no measurement, padded; depth_size (N, 2) its true size;
                                                   float16 under storage jpeg
        labels      (N, T, H, W) uint8             class index, 255 void; or (N, T) PNG bytes (png, jpeg)
        checksums   (N, F) uint32                  CRC-32 of each item's stored bytes per dataset (attribute
                                                   `columns` names them): the array as stored (depth: its true
                                                   size), or the item's encoded frames one after the other

Every read checks the item's checksums before it decodes anything, so damaged bytes raise PreparedDataError
naming the shard, the split, the item and the field, even where they would still decode (a JPEG does). The
check changes no value read. A folder of format 1 or 2 (no checksums) is refused: prepare it again.

Storage (`datasets.<ds>.storage`, STORAGE; recorded in the manifest and in each shard's attributes):
- raw: every field a gzip-4 array. Lossless, and on the stand-ins' 64x128 frames the fastest to read (a PNG
  decode made the default graph ~4% slower).
- png: images and labels PNG (zlib level 1), depth float32 byte-shuffled before gzip. Lossless: a prepared item
  reads back bit for bit, and trains and evaluates to the same numbers as raw.
- jpeg: images JPEG quality 95, labels PNG, depth float16 byte-shuffled (relative error <= 2^-11 = 4.9e-4, so an
  Eigen metric moves by < 1e-4). Lossy within those bounds; at 768x384 a sixth of raw's bytes per snippet, and
  the loader reads it faster than raw (bench/storage.py, reports/scale.md).

Writing is resumable (finished shards in ``<out_dir>.partial/`` are reused when their items match and every
item reads back whole) and atomic (``out_dir`` appears only when complete; each shard is written under a name
unique to its writer and renamed when verified), and byte-deterministic: no HDF5 timestamps, fixed chunks,
gzip. A killed `prepare` takes its worker processes with it (Linux), and a full disk stops it at the first
failed write with DiskFullError naming the shard; the old ``out_dir`` stays as it was. A shard that cannot be
read later raises PreparedDataError naming it.
"""
from bss.data.snippets.augment import mirror, scale_crop
from bss.data.snippets.layout import (FORMAT_VERSION, MANIFEST, STORAGE, PreparedDataError, Sample, SplitSource,
                                      read_manifest)
from bss.data.snippets.readers import (STATISTICS_SNIPPETS, FrameMaps, PreparedSplit, SnippetDataset,
                                       snippet_frame_batches)
from bss.data.snippets.writers import write_prepared

__all__ = ["FORMAT_VERSION", "MANIFEST", "STATISTICS_SNIPPETS", "STORAGE", "FrameMaps", "PreparedDataError",
           "PreparedSplit", "Sample", "SnippetDataset", "SplitSource", "mirror", "read_manifest", "scale_crop",
           "snippet_frame_batches", "write_prepared"]
