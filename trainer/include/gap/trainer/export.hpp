#pragma once
/// @file export.hpp
/// `gap-train export`: a gap dataset (docs/dataset-format.md) in the formats researchers
/// load from Python (docs/python.md, "Export formats"). Torch-free.
///
///   npz      OUT/index.json + OUT/episode_NNNNNN.npz per episode (numpy.load), every
///            dataset array of the episode under its dataset name
///   lerobot  a LeRobot v2.0 dataset: meta/info.json, meta/episodes.jsonl, meta/tasks.jsonl,
///            meta/stats.json, data/chunk-CCC/episode_NNNNNN.parquet (LeRobot's per-frame
///            columns and ours; our own minimal parquet writer: PLAIN, uncompressed, REQUIRED
///            columns and fixed-length lists), videos/chunk-CCC/observation.images.CAM/
///            episode_NNNNNN.mp4 (OpenCV, mp4v)
///
/// The output is written under a temporary name beside OUT and renamed at the end: a failed
/// export leaves nothing behind.

#include <cstdint>
#include <string>
#include <vector>

namespace gap::trainer {

/// What to write.
struct ExportOptions {
  std::string format = "npz";  ///< "npz" or "lerobot"
  bool videos = true;          ///< lerobot: frames as mp4 (OpenCV, mp4v); false: no camera streams
  int chunk_size = 1000;       ///< lerobot: episodes per data/chunk-CCC folder (LeRobot's default)
};

/// What was written.
struct ExportReport {
  std::string format, out;
  uint64_t episodes = 0;
  int64_t frames = 0;
  uint64_t files = 0, bytes = 0;
  double fps = 0;  ///< frames per second of the dataset (policy ticks), from its utimes
  std::string to_json() const;
};

/// Exports the dataset at `data_dir` into `out_dir`, which must not exist (or be an empty
/// directory). @throws std::invalid_argument on bad options, an existing `out_dir` or (lerobot
/// with videos) a camera of odd width or height,
/// std::runtime_error if the dataset cannot be opened or on I/O errors (nothing left behind).
ExportReport export_dataset(const std::string& data_dir, const std::string& out_dir, const ExportOptions& options);

/// One array for write_npz: `descr` is numpy's ("<f4", "<i8", "|u1", "|b1", ...); `data`
/// holds prod(shape) elements of that type, C order.
struct NpyArray {
  std::string name;  ///< the key in numpy.load's result ("state"); ".npy" is appended
  std::string descr;
  std::vector<int64_t> shape;
  const void* data = nullptr;
  uint64_t bytes = 0;
};

/// Writes `arrays` as an uncompressed .npz (a ZIP of .npy files, as numpy.savez).
/// @throws std::runtime_error on I/O errors or a member over 4 GiB (no ZIP64).
uint64_t write_npz(const std::string& path, const std::vector<NpyArray>& arrays);

}  // namespace gap::trainer
