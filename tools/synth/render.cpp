#include "tools/synth/render.h"

#include <atomic>
#include <cmath>
#include <functional>
#include <thread>

#include "tools/synth/rng.h"

namespace mavloc::synth {

void ParallelRows(int rows, int threads, const std::function<void(int)>& fn) {
  threads = std::max(1, threads);
  if (threads == 1) {
    for (int r = 0; r < rows; ++r) fn(r);
    return;
  }
  std::atomic<int> next{0};
  std::vector<std::thread> pool;
  for (int t = 0; t < threads; ++t)
    pool.emplace_back([&] {
      for (int r = next++; r < rows; r = next++) fn(r);
    });
  for (auto& th : pool) th.join();
}

Vec2 SampleOffset(int k, int spp, uint64_t h) {
  if (spp <= 1) return Vec2(0, 0);
  // Jittered n-rooks: one sample per row and per column stratum.
  const double j1 = Unit(Hash(h, k, 1)), j2 = Unit(Hash(h, k, 2));
  const int perm = static_cast<int>((k * 5 + 3 + (h % spp)) % spp);
  return Vec2((k + j1) / spp - 0.5, (perm + j2) / spp - 0.5);
}

namespace {

inline void Store(const Shader& shader, const Vec3& sum, int spp, uint8_t* bgr) {
  for (int c = 0; c < 3; ++c) {
    const double v = shader.ToneMap(sum[c] / spp);
    bgr[2 - c] = static_cast<uint8_t>(std::clamp(v + 0.5, 0.0, 255.0));
  }
}

}  // namespace

cv::Mat RenderEquirect(const Shader& shader, const Mat3& world_from_body, const Vec3& position, int width, int spp,
                       uint64_t image_seed, int threads) {
  const int height = width / 2;
  cv::Mat img(height, width, CV_8UC3);
  const Equirectangular eq{width, height};
  const double pixel_angle = 2 * kPi / width;
  ParallelRows(height, threads, [&](int v) {
    uint8_t* row = img.ptr<uint8_t>(v);
    for (int u = 0; u < width; ++u) {
      const uint64_t ph = Hash(image_seed, static_cast<uint64_t>(v) * width + u);
      Vec3 sum = Vec3::Zero();
      for (int k = 0; k < spp; ++k) {
        const Vec2 o = SampleOffset(k, spp, ph);
        const Vec3 dir = world_from_body * eq.BodyRay(Vec2(u + o.x(), v + o.y()));
        sum += shader.Trace(position, dir.normalized(), pixel_angle);
      }
      Store(shader, sum, spp, row + 3 * u);
    }
  });
  return img;
}

CameraRays CameraRays::Make(const PinholeCamera& camera, int spp, uint64_t seed, int threads) {
  CameraRays r;
  r.camera = camera;
  r.spp = std::max(1, spp);
  r.rays.resize(static_cast<size_t>(camera.width) * camera.height * r.spp);
  ParallelRows(camera.height, threads, [&](int v) {
    for (int u = 0; u < camera.width; ++u) {
      const uint64_t ph = Hash(seed, static_cast<uint64_t>(v) * camera.width + u);
      for (int k = 0; k < r.spp; ++k) {
        const Vec2 o = SampleOffset(k, r.spp, ph);
        const Vec3 ray = camera.Unproject(Vec2(u + o.x(), v + o.y()));
        r.rays[(static_cast<size_t>(v) * camera.width + u) * r.spp + k] = ray.normalized().cast<float>();
      }
    }
  });
  return r;
}

cv::Mat RenderCamera(const Shader& shader, const CameraRays& rays, const std::vector<Pose>& sample_poses, int threads) {
  const int w = rays.camera.width, h = rays.camera.height, spp = rays.spp;
  const double pixel_angle = 1.0 / rays.camera.fx;
  cv::Mat img(h, w, CV_8UC3);
  ParallelRows(h, threads, [&](int v) {
    uint8_t* row = img.ptr<uint8_t>(v);
    for (int u = 0; u < w; ++u) {
      Vec3 sum = Vec3::Zero();
      for (int k = 0; k < spp; ++k) {
        const Pose& pose = sample_poses[static_cast<size_t>(k) % sample_poses.size()];
        const Vec3 cam = rays.rays[(static_cast<size_t>(v) * w + u) * spp + k].cast<double>();
        sum += shader.Trace(pose.position, (pose.world_from_cam * cam).normalized(), pixel_angle);
      }
      Store(shader, sum, spp, row + 3 * u);
    }
  });
  return img;
}

}  // namespace mavloc::synth
