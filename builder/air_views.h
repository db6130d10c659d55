// Geometry-based air views (docs/design.md#the-heavy-work-is-offline): the
// panorama re-projected, through the cadastral model, into virtual cameras
// placed where drones fly, 5-15 m above the street and about 10 m from the
// facade they look at, with the drone camera's field of view.
//
// Why: the affine tilts of ASIFT (builder/view_simulation.h) bridge a change
// of viewing angle on one plane, but not the change of scale and vertical
// perspective between a car 2.5 m above the road and a drone at 10 m, nor
// the 60 deg drone lens against a 90 deg cutout (the drone sees a facade at
// about twice the cutout's pixels per metre). Since every panorama pixel has
// a 3D point, the builder can instead render the view a drone would see:
// every air-view pixel casts its ray into the model, the hit point is looked
// up in the panorama (if the panorama sees it: an occlusion ray from the
// panorama centre), and features detected on that view keep the exact 3D
// point of their ray. Facade detail that the model lacks (balconies, recesses)
// is projected flat onto the wall, a distortion the descriptors tolerate
// much better than a 2-3x scale gap.
//
// Each air view is stored in the tile as one more cutout (its own pinhole,
// pose and features, id "<pano>_a090_h08.5"), so the runtime's candidate
// search, matching, pooling and plausibility apply unchanged.
#pragma once

#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "builder/coordinate_map.h"
#include "builder/raycaster.h"
#include "common/camera.h"
#include "common/rotation.h"

namespace mavloc {

struct AirViewOptions {
  bool enabled = true;
  // Yaws relative to the panorama's forward (90: right side of the street);
  // 30 deg steps with a 60 deg lens cover each side by halves.
  std::vector<double> yaws_deg = {0, 60, 90, 120, 180, 240, 270, 300};
  // Heights above the panorama centre (the car camera is about 2.5 m above
  // the road, so 3.5, 8.5 and 12.5 m are drones at about 6, 11 and 15 m).
  // 10% of the flights' frames are more than 11 m above the car camera:
  // without 12.5 small's frames 40-75 (11-12 m) get no fix and small has
  // 79.0% at (0.5 m, 5 deg) against 83.5%. A second, closer standoff (5 m)
  // for the side views instead gives 76.0%: those frames are too high, not
  // too close.
  std::vector<double> heights_m = {3.5, 8.5, 12.5};
  double pitch_deg = -6;          // drones look level or slightly down
  double hfov_deg = 60;           // the AR.Drone front camera's (fx 558 at 640 px)
  int width = 640;
  int height = 360;
  // Side views: the camera moves along its viewing direction so that the
  // facade ahead is standoff_m away, by at most max_shift_m, keeping at
  // least min_clearance_m from the facade behind it.
  double standoff_m = 10;
  double max_shift_m = 6;
  double min_clearance_m = 1.5;
  double facade_search_m = 30;    // farther than this: no facade ahead, no shift
  // A panorama ray meeting the surface at a grazing angle smears one
  // panorama pixel over many view pixels: such pixels get no features.
  double min_panorama_incidence_cos = 0.25;
  int feature_margin_px = 6;      // features keep this far from unseen pixels
  // Multi-view consistency (with neighbouring panoramas, RenderAirView):
  // a pixel keeps its 3D point only where a neighbour shows the same
  // texture there (normalised cross-correlation of consistency_window_px
  // patches of the two renderings at least min_consistency_ncc).
  int consistency_neighbours = 2;      // nearest other panoramas consulted (0: no check)
  double max_neighbour_distance_m = 30;
  int consistency_window_px = 15;
  double min_consistency_ncc = 0.5;
  std::string Check() const;      // empty if valid, else the reason
  std::string Text() const;       // for stage stamps
};

struct AirView {
  std::string id;        // "<pano>_a090_h08.5"
  double yaw_deg = 0;    // relative to the panorama's forward
  double pitch_deg = 0;
  double height_m = 0;   // above the panorama centre
  double shift_m = 0;    // along the viewing direction (> 0: towards the facade)
  PinholeCamera camera;  // undistorted pinhole
  Pose world_from_cam;   // absolute
};

// The air views of one panorama (pose: the refined panorama pose). The
// views are level with the panorama's forward heading, whatever its roll
// and pitch. Deterministic.
std::vector<AirView> PlanAirViews(const std::string& pano_id, const Pose& world_from_pano, const RayCaster& caster,
                                  const AirViewOptions& options);

// A panorama as the air views read it: 8-bit, any channel count, width =
// 2 * height, and its (refined) pose.
struct PanoramaImage {
  const cv::Mat* image = nullptr;
  Pose world_from_pano;
};

// Renders one air view from the panorama. *image: the view (pixels the
// panorama does not see show what the panorama sees in that direction, so
// the picture stays natural); *map: the view's coordinate map (cast with
// `mesh` for reproducible points), NaN where the model is hit but the
// panorama does not see the point, sees it at a grazing angle, or within
// feature_margin_px of such a pixel, so that features are only kept where
// the view shows the right texture.
//
// neighbours (optional: other panoramas near this one): then a pixel also
// needs a neighbour that sees its point and shows the same texture there.
// Why: where the city has what the model lacks (a balcony, an awning, a
// parked van), the panorama paints that object onto the wall behind it, at
// the place where its ray meets the wall; the point is then wrong by metres,
// and wrong in a way that fits the panorama's own viewpoint, so a drone fix
// from such matches is pulled towards the car camera (measured: fixes 5-8 m
// too low on the small world). A second viewpoint paints the object
// elsewhere on the wall, so its texture disagrees there; texture on the
// model's surfaces agrees. Returns the share of pixels that keep a 3D point.
double RenderAirView(const PanoramaImage& panorama, const std::vector<PanoramaImage>& neighbours,
                     const RayCaster& caster, const Mesh* mesh, const AirView& view, const Vec3& origin,
                     const AirViewOptions& options, cv::Mat* image, CoordinateMap* map);

}  // namespace mavloc
