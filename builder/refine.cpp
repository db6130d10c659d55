#include "builder/refine.h"

#include <cmath>
#include <limits>

#include "common/csv.h"

namespace mavloc {

std::string RefineOptions::Check() const { return ""; }

SkylineModel::SkylineModel(const Mesh& mesh, const RayCaster& caster) : caster_(&caster) {
  (void)mesh;
}

void SkylineModel::Skyline(const Pose&, int columns, double, double* elevation_deg) const {
  for (int j = 0; j < columns; ++j) elevation_deg[j] = std::numeric_limits<double>::quiet_NaN();
}

cv::Mat RenderModelMask(const RayCaster&, const Pose&, int width, double) {
  return cv::Mat(width / 2, width, CV_8UC1, cv::Scalar(128));
}

// Placeholder: passes the geotag through unrefined (the real method lands next).
RefineReport RefinePanoramaPose(const cv::Mat& equirect_bgr, const Pose& world_from_pano_initial, const SkylineModel&,
                                const RefineOptions&, cv::Mat* overlay_before, cv::Mat* overlay_after) {
  RefineReport r;
  r.refined = false;
  r.reason = "not implemented yet";
  r.initial = r.final = world_from_pano_initial;
  if (overlay_before) *overlay_before = equirect_bgr.clone();
  if (overlay_after) *overlay_after = equirect_bgr.clone();
  return r;
}

void WriteRefineReport(const std::string& csv_path, const std::vector<std::pair<std::string, RefineReport>>& reports) {
  CsvWriter w(csv_path, {"pano_id", "refined", "reason"});
  for (const auto& [id, r] : reports) w.Row({id, r.refined ? "1" : "0", r.reason});
  w.Close();
}

}  // namespace mavloc
