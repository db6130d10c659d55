// Image formation for mavloc-synth: equirectangular panoramas and raw
// (distorted) pinhole frames, ray traced through a Shader with a few
// stratified samples per pixel (antialiasing; for frames also spread over the
// exposure time: motion blur), on several threads. Output bytes never depend
// on the thread count or order: every pixel's samples are a pure function of
// (image seed, pixel).
#pragma once

#include <cstdint>
#include <functional>
#include <vector>

#include <opencv2/core.hpp>

#include "common/camera.h"
#include "tools/synth/shading.h"

namespace mavloc::synth {

// Sub-pixel offsets (in [-0.5, 0.5)^2) of sample k of spp for one pixel.
Vec2 SampleOffset(int k, int spp, uint64_t pixel_hash);

// An equirectangular panorama (docs/dataset.md#frames-and-conventions) of width x 2 height at
// the pose world_from_body, position: 8-bit BGR.
cv::Mat RenderEquirect(const Shader& shader, const Mat3& world_from_body, const Vec3& position, int width, int spp,
                       uint64_t image_seed, int threads);

// Camera-frame rays of every pixel and sample of a (distorted) camera,
// computed once per camera by PinholeCamera::Unproject (exact distortion).
struct CameraRays {
  PinholeCamera camera;
  int spp = 1;
  std::vector<Eigen::Vector3f> rays;  // (v * width + u) * spp + k
  static CameraRays Make(const PinholeCamera& camera, int spp, uint64_t seed, int threads);
};

// A raw frame: sample k of every pixel is traced from sample_poses[k]
// (world_from_cam at a time inside the exposure; size spp). 8-bit BGR.
cv::Mat RenderCamera(const Shader& shader, const CameraRays& rays, const std::vector<Pose>& sample_poses, int threads);

// Runs fn(row) for rows 0..rows-1 on `threads` threads (dynamic schedule).
void ParallelRows(int rows, int threads, const std::function<void(int)>& fn);

}  // namespace mavloc::synth
