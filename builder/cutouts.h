// Perspective cutouts of an equirectangular panorama (docs/dataset.md#frames-and-conventions:
// relative yaw a, pitch b, hfov, W x H; R_world_from_cam =
// R_world_from_pano * Rz(-a) * Rx(b) * R_body_from_cam).
//
// The default set, chosen for the air-ground case (docs/builder.md):
// 8 yaws every 45 deg (0, 45, ..., 315) at pitch 20 deg, hfov 90 deg,
// 640 x 360 px. Why: the drone flies 5-15 m up and sees facades from any
// side of the street, so the database must cover the full 360 deg (the seed
// used one cutout, yaw 90 deg, and every frame looking elsewhere was lost);
// 45 deg steps with a 90 deg hfov make neighbouring cutouts overlap by half,
// so every facade point appears near the centre (least distorted) of some
// cutout; pitch 20 deg lifts the view (vertical fov 58.7 deg: -9 .. +49 deg
// elevation) towards the upper storeys the drone sees, and keeps little
// street surface; 640 x 360 matches the AR.Drone frame size, so scales agree.
#pragma once

#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "common/camera.h"

namespace mavloc {

struct CutoutSetOptions {
  std::vector<double> yaws_deg = {0, 45, 90, 135, 180, 225, 270, 315};  // relative to the panorama's forward
  double pitch_deg = 20;
  double hfov_deg = 90;
  int width = 640;
  int height = 360;
  // Empty if valid, else the reason.
  std::string Check() const;
};

std::vector<CutoutSpec> MakeCutoutSpecs(const CutoutSetOptions& options);

// "<pano_id>_y045_p20": yaw and pitch rounded to whole degrees, or with one
// decimal ("_y022.5") where they are not whole.
std::string CutoutId(const std::string& pano_id, const CutoutSpec& spec);

enum class CutoutInterpolation { kBilinear, kBicubic };

// Renders perspective cutouts of one panorama (8-bit, any channel count;
// width = 2 * height). The longitude wraps around seamlessly. When the
// panorama is much denser than the cutouts (more than 1.5x their focal
// length in pixels per radian) it is first reduced with area averaging to
// 1.25x, so the cutouts do not alias.
std::vector<cv::Mat> RenderCutouts(const cv::Mat& panorama, const std::vector<CutoutSpec>& specs,
                                   CutoutInterpolation interpolation = CutoutInterpolation::kBicubic);

// Sampling positions of a cutout's pixels in a panorama of the given size
// (u in [-0.5, W - 0.5), v in [-0.5, H - 0.5)), CV_32F maps for cv::remap.
void CutoutSamplingMaps(const CutoutSpec& spec, const Equirectangular& panorama, cv::Mat* map_u, cv::Mat* map_v);

}  // namespace mavloc
