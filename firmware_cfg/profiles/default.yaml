%YAML:1.0
---
# mavloc-localize default runtime profile. Identical to the defaults compiled
# into runtime/profile.h (a test checks it); firmware_cfg/README.md explains
# every field. Keys left out keep their default; unknown keys are refused.

# ---- time and threads ----
budget_ms: 200.0            # per-frame budget from capture to pose, ms; 0 = unlimited
threads: 2                  # 1 or 2 (capture+undistort+features overlap matching+pose)
ring_slots: 3               # prepared frames queued between the two threads
seed: "1"                   # RANSAC / Monte Carlo seed (a string: FileStorage ints are 32-bit)

# ---- features ----
max_keypoints: 1500
fast_threshold: 12

# ---- candidates ----
candidate_radius_m: 40.0
max_candidates: 8
candidate_max_heading_diff_deg: 90.0   # 180: heading not used
candidate_heading_weight_m_per_deg: 0.15   # ranking: metres per degree of heading difference
candidate_height_weight: 1.0               # ranking: metres per metre of height difference
prior_max_age_s: 5.0
global_candidates: 8
max_db_features_per_cutout: 1200     # the strongest of each cutout; the tiles hold ~1600

# ---- matching and verification ----
max_matches: 4096
match_ratio: 0.85
match_max_distance_bits: 64
match_mutual: true
match_kernel: "best"
verify_neighbourhood: true
verify_homography: true
verify_homography_px: 8.0
verify_min_matches: 6
pool_candidates: true

# ---- pose ----
max_ransac_iterations: 1000
reprojection_threshold_px: 2.0
ransac_confidence: 0.95
min_inliers: 12
refine_iterations: 10
pnp_final_inlier_sigmas: 3.5  # final refit over the points within 3.5 sigma of the estimated noise; 0: RANSAC inliers
pnp_final_refit_rounds: 3
pnp_lo_max_points: 256       # RANSAC's local optimisation on at most 256 inliers (evenly strided); the final refit uses all; 0: all

# ---- uncertainty ----
pixel_sigma_px: 1.0         # 0: estimated from the inlier residuals
monte_carlo_subsets: 200
monte_carlo_subset_size: 8
monte_carlo_min_valid: 20
max_position_sigma_m: 10.0
max_yaw_sigma_deg: 2.5            # every fix above it on small and zurich was a gross error
covariance: "larger"        # analytic | monte_carlo | larger
covariance_scale: 1.0
model_position_sigma_m: 0.15        # the tile's own error, added to every fix's E, N, U variance
model_yaw_sigma_deg: 0.1

# ---- plausibility ----
max_distance_to_cutout_m: 25.0
max_distance_to_gps_m: 40.0         # horizontal, from the frame's GPS fix; 0: not checked
pano_height_above_ground_m: 2.5
min_height_above_ground_m: -1.0
max_height_above_ground_m: 120.0
max_mag_yaw_diff_deg: 45.0          # 180: the magnetometer is not used
max_sonar_height_diff_m: 2.0        # fix height above ground vs the sonar's agl_m
ambiguity_inlier_ratio: 0.5         # a second pose with this share of inliers: ambiguous; 0: off
ambiguity_min_separation_m: 1.0

# ---- tracking (visual odometry + filter, docs/tracking.md) ----
tracking: true
vo_max_ransac_iterations: 200
vo_max_error_px: 1.5
vo_min_inliers: 15
tracker_gate_chi2: 16.25            # 4 dof, 3 sigma
tracker_max_rejected_streak: 4      # agreeing rejected fixes in a row that end the track (1..16)
tracker_gps_sigma_m: 4.0            # GPS gate for fixes that start a track; 0: GPS not used
tracker_gps_height_sigma_m: 1.6     # GPS height check against vertical look-alikes; 0: off
# while tracking, the fused pose is the next frame's candidate prior
# (a comment after a true/false would be read as part of the value)
tracker_prior: true
# pitch and roll from the frame's vertical vanishing point (runtime/vertical.h)
tracker_vertical: true
# ... and the VO step's climb corrected with the tilt (its pitch/climb correlation)
tracker_vertical_coupling: true
# a fix whose tilt disagrees with the vanishing point is refused (0: off)
fix_tilt_sigma_deg: 1.0
# the VO's rotation constrained by both frames' vanishing points (off: no gain measured)
vo_vertical: false
tracker_max_gap_s: 30.0
tracker_max_position_sigma_m: 10.0
tracker_height_gate_chi2: 9.0       # the height innovation alone, 1 dof, 3 sigma (storey look-alikes); 0: off
tracker_max_step_turn_deg: 120.0    # a VO step turning back more than this is predicted without VO (never twice in a row); 180: off
tracker_init_min_baseline_m: 1.5
tracker_mag_noise_deg: 3.0
tracker_mag_bias_sigma_deg: 6.0
