%YAML:1.0
---
# mavloc-localize runtime profile. Keys left out keep their default; unknown
# keys are refused. Every field, its range, unit and meaning: runtime/profile.h
# and firmware_cfg/README.md.

# ---- time and threads ----
budget_ms: 200.0                            # >= 0 ms
threads: 2                                  # [1, 2]
ring_slots: 3                               # [2, 64] frames
max_memory_mb: 1024                         # [16, 1048576] MiB
seed: "1"                                   # any

# ---- features ----
max_keypoints: 1500                         # [8, 65536] features
fast_threshold: 12                          # [1, 255] grey levels

# ---- candidates ----
candidate_radius_m: 40.0                    # > 0 m
max_candidates: 8                           # [1, 256] cutouts
candidate_max_heading_diff_deg: 90.0        # (0, 180] deg
candidate_heading_weight_m_per_deg: 0.15    # [0, 10] m/deg
candidate_height_weight: 1.0                # [0, 100] m/m
prior_max_age_s: 5.0                        # >= 0 s
global_candidates: 8                        # [1, 256] cutouts
max_db_features_per_cutout: 1200            # [16, 4194304] features

# ---- matching and verification ----
max_matches: 4096                           # [16, 1048576] matches
match_ratio: 0.85                           # (0, 1]
match_max_distance_bits: 64                 # [1, 512] bits
match_mutual: true
match_kernel: "best"                        # best, avx512, avx2, neon, portable
verify_neighbourhood: true
verify_homography: true
verify_homography_px: 8.0                   # > 0 px
verify_min_matches: 6                       # >= 4 matches
pool_candidates: true

# ---- pose ----
max_ransac_iterations: 1000                 # [1, 100000] iterations
reprojection_threshold_px: 2.0              # > 0 px
ransac_confidence: 0.95                     # (0, 1)
min_inliers: 12                             # >= 6 matches
refine_iterations: 10                       # [0, 100] iterations
pnp_final_inlier_sigmas: 3.5                # [0, 10] sigma
pnp_final_refit_rounds: 3                   # [0, 10] rounds
pnp_lo_max_points: 256                      # >= 0 matches

# ---- uncertainty ----
pixel_sigma_px: 1.0                         # >= 0 px
monte_carlo_subsets: 200                    # [0, 100000] subsets
monte_carlo_subset_size: 8                  # >= 4 matches
monte_carlo_min_valid: 20                   # >= 2 subsets
max_position_sigma_m: 10.0                  # > 0 m
max_yaw_sigma_deg: 2.5                      # > 0 deg
covariance: "larger"                        # analytic, monte_carlo, larger
covariance_scale: 1.0                       # > 0
model_position_sigma_m: 0.15                # >= 0 m
model_yaw_sigma_deg: 0.1                    # >= 0 deg

# ---- plausibility ----
max_distance_to_cutout_m: 25.0              # > 0 m
max_distance_to_gps_m: 40.0                 # >= 0 m
pano_height_above_ground_m: 2.5             # finite m
min_height_above_ground_m: -1.0             # finite m
max_height_above_ground_m: 120.0            # finite m
max_mag_yaw_diff_deg: 45.0                  # (0, 180] deg
max_sonar_height_diff_m: 2.0                # > 0 m
ambiguity_inlier_ratio: 0.5                 # [0, 1]
ambiguity_min_separation_m: 1.0             # >= 0 m

# ---- tracking ----
tracking: true
vo_max_ransac_iterations: 200               # [1, 100000] iterations
vo_max_error_px: 1.5                        # > 0 px
vo_min_inliers: 15                          # >= 8 matches
tracker_gate_chi2: 16.25                    # > 0
tracker_max_rejected_streak: 4              # [1, 16] fixes
tracker_gps_sigma_m: 4.0                    # >= 0 m
tracker_gps_height_sigma_m: 1.6             # >= 0 m
tracker_prior: true
tracker_vertical: true
tracker_vertical_coupling: true
fix_tilt_sigma_deg: 1.0                     # [0, 90] deg
vo_vertical: false
tracker_max_gap_s: 30.0                     # > 0 s
tracker_max_position_sigma_m: 10.0          # > 0 m
tracker_height_gate_chi2: 9.0               # >= 0
tracker_max_step_turn_deg: 120.0            # (0, 180] deg
tracker_init_min_baseline_m: 1.5            # > 0 m
tracker_mag_noise_deg: 3.0                  # > 0 deg
tracker_mag_bias_sigma_deg: 6.0             # >= 0 deg
tracker_vo_step_sigma: 0.05                 # [0, 1]
tracker_scale_walk_per_sqrt_s: 0.01         # [0, 1] 1/sqrt(s)
tracker_position_walk_m_per_sqrt_s: 0.05    # [0, 10] m/sqrt(s)
tracker_yaw_walk_deg_per_sqrt_s: 0.1        # [0, 10] deg/sqrt(s)
