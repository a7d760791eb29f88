"""SLAM parameters, named after RTAB-Map's where one exists.

The TOML keys (and ``--set`` keys) are RTAB-Map's, e.g. ``slam.Grid/CellSize``.
Parameters with no RTAB-Map counterpart keep RTAB-Map's ``Group/Name`` style under
the group they belong to.  docs/slam.md holds the one documented table.
"""

from __future__ import annotations

from dataclasses import dataclass

from replay.config import param


@dataclass
class SlamConfig:
    """Parameters of the RGB-D SLAM stand-in (see docs/slam.md)."""

    # -- odometry -------------------------------------------------------------------------------
    odom_strategy: str = param("point_to_plane", "odometry method: Open3D's tensor RGB-D odometry "
                               "(point_to_plane, intensity, hybrid) or planar_intensity (direct "
                               "photometric alignment in x, y, yaw: replay/slam/planar.py)",
                               key="Odom/Strategy",
                               choices=("point_to_plane", "intensity", "hybrid", "planar_intensity"))
    odom_fallback_strategy: str = param("intensity", "method tried when the first one's estimate is implausible",
                                        key="Odom/FallbackStrategy",
                                        choices=("none", "point_to_plane", "intensity", "hybrid",
                                                 "planar_intensity"))
    odom_min_planar_constraint: float = param(0.1, "keyframes whose surface normals constrain planar motion "
                                              "less than this (0-0.5) are tracked with the fallback method",
                                              key="Odom/MinPlanarConstraint", range=(0.0, 0.5))
    odom_degenerate_strategy: str = param("hybrid", "method for keyframes below Odom/MinPlanarConstraint "
                                          "(hybrid is their fallback, or intensity if this is hybrid)",
                                          key="Odom/DegenerateStrategy",
                                          choices=("intensity", "hybrid"))
    odom_depth_max: float = param(8.0, "depth beyond this (m) is ignored by odometry",
                                  key="Odom/DepthMax", range=(0.2, 50.0))
    odom_depth_outlier: float = param(0.07, "registration ignores pixel pairs whose depths differ by more than "
                                      "this (m); Open3D's depth_outlier_trunc", key="Odom/DepthOutlierTrunc",
                                      range=(0.001, 10.0))
    odom_depth_huber: float = param(0.05, "Huber threshold (m) of the registration's depth residuals; "
                                    "Open3D's depth_huber_delta", key="Odom/DepthHuberDelta", range=(0.001, 10.0))
    odom_iterations: list[int] = param([20, 10, 5], "iterations per pyramid level, coarsest first (Open3D's order; "
                                       "planar_intensity reads it finest first)",
                                       key="Odom/Iterations")
    odom_fallback_iterations: list[int] = param([15, 8], "iterations per pyramid level of the fallback "
                                                "method, coarsest first", key="Odom/FallbackIterations")
    odom_keyframe_thr: float = param(0.6, "new keyframe when odometry fitness falls below this",
                                     key="Odom/KeyFrameThr", range=(0.0, 1.0))
    odom_keyframe_translation: float = param(0.3, "new keyframe after this translation from the last (m)",
                                             key="Odom/KeyFrameTranslation", range=(0.01, 10.0))
    odom_keyframe_rotation: float = param(12.0, "new keyframe after this rotation from the last (deg)",
                                          key="Odom/KeyFrameRotation", range=(0.5, 180.0))
    odom_planar: bool = param(True, "project every estimate to SE(2) (x, y, yaw): the robot drives on a floor",
                              key="Odom/Holonomic2D")
    odom_holonomic: bool = param(True, "the robot can move sideways (as RTAB-Map, on by default: off, the large "
                                 "flats' tracking drifted more, docs/slam.md); false for a differential "
                                 "drive, whose step from one frame to the next is an arc: its sideways part "
                                 "follows from the forward part and the turn (y = x tan(yaw / 2)), so "
                                 "a step off that arc by more than Odom/LateralTolerance is implausible "
                                 "and Odom/FeatureFallback solves for the forward part and the turn alone",
                                 key="Odom/Holonomic")
    odom_lateral_tolerance: float = param(0.035, "with Odom/Holonomic false: how far (m) a frame-to-frame step "
                                          "may be off the arc sideways", key="Odom/LateralTolerance",
                                          range=(0.0, None))
    # -- tracking loss ----------------------------------------------------------------------------
    odom_loss_merge: float = param(1.0, "a loss within this many seconds of a relocalisation continues "
                                   "the same loss event (is not counted again)", key="Odom/LossMerge",
                                   range=(0.0, 60.0))
    odom_min_fitness: float = param(0.25, "odometry with lower fitness (inlier fraction) is a failure",
                                    key="Odom/MinFitness", range=(0.0, 1.0))
    odom_max_rmse: float = param(0.05, "odometry with a larger inlier RMSE is a failure",
                                 key="Odom/MaxInlierRmse", range=(0.0, None))
    odom_max_translation: float = param(0.1, "a frame-to-frame jump larger than this (m) beyond the "
                                        "motion guess is implausible", key="Odom/MaxTranslation",
                                        range=(0.0, None))
    odom_max_rotation: float = param(8.0, "a frame-to-frame turn larger than this (deg) beyond the "
                                     "motion guess is implausible", key="Odom/MaxRotation",
                                     range=(0.0, 180.0))
    odom_max_speed: float = param(0.35, "frame-to-frame motion faster than this (m/s, + 2 cm) is implausible",
                                  key="Odom/MaxSpeed", range=(0.0, None))
    odom_max_turn_rate: float = param(60.0, "frame-to-frame turning faster than this (deg/s, + 2°) is implausible",
                                      key="Odom/MaxTurnRate", range=(0.0, None))
    odom_fallback_translation: float = param(0.04, "an estimate this far (m) from the motion prior also "
                                             "tries the fallback method; the closer of the two wins",
                                             key="Odom/FallbackTranslation", range=(0.0, None))
    odom_fallback_rotation: float = param(4.0, "an estimate this far (deg) from the motion prior also "
                                          "tries the fallback method", key="Odom/FallbackRotation",
                                          range=(0.0, 180.0))
    odom_degenerate_motion_prior: bool = param(True, "on a keyframe below Odom/MinPlanarConstraint, the "
                                               "direction its surfaces leave unconstrained (along a plain "
                                               "wall ahead) keeps the motion guess", key="Odom/DegenerateMotionPrior")
    odom_degenerate_step_check: float = param(0.1, "on such a keyframe the frame is also registered "
                                              "against the previous frame (point-to-plane, from the last "
                                              "step) where its own surfaces constrain the unconstrained "
                                              "direction (Odom/DegenerateStepConstraint); where the "
                                              "estimate along that direction is farther than this (m) "
                                              "from the chain of those steps since the keyframe, it "
                                              "takes the chain's (0: off)",
                                              key="Odom/DegenerateStepCheck", range=(0.0, None))
    odom_degenerate_step_start: bool = param(False, "Odom/DegenerateStepCheck: where the chain of frame-to-frame "
                                             "steps is measured, the dense registration also starts from it "
                                             "along the keyframe's unconstrained direction (the view fits "
                                             "itself at several offsets there, and the registration settles in "
                                             "the basin it starts in; off: the scripted loops' drift "
                                             "doubled, docs/slam.md)",
                                             absent=False, key="Odom/DegenerateStepStart")
    odom_degenerate_turn_from_planes: bool = param(True, "where Odom/DegenerateStrategy led on a view that leaves "
                                                   "one direction of planar motion unconstrained, the frame is "
                                                   "also registered point-to-plane from its estimate, and takes "
                                                   "that pose but for its position along the direction, which "
                                                   "keeps the degenerate strategy's: point-to-plane gets the "
                                                   "heading there from any start, hybrid keeps part of the "
                                                   "error it starts with (not on a view with no surface normal "
                                                   "in range: point-to-plane stands still there)",
                                                   absent=False, key="Odom/DegenerateTurnFromPlanes")
    odom_degenerate_corners: bool = param(True, "on a frame whose keyframe (or, where Odom/DegenerateStrategy "
                                          "led, whose own view) leaves one direction of planar motion "
                                          "unconstrained, the position along it is the corners' step from "
                                          "the previous frame's (Odom/FeatureCheck's corners), where the "
                                          "dense estimate and that step are plausible: along a corridor "
                                          "whose far end is out of range only texture measures the motion",
                                          absent=False, key="Odom/DegenerateCorners")
    odom_degenerate_corners_rotation: float = param(0.25, "Odom/DegenerateCorners: largest difference (deg) "
                                                   "between the corners' turn and the dense estimate's for their "
                                                   "step to be taken (on a turn in place the corners trade "
                                                   "turn for sideways motion)", key="Odom/DegenerateCornersRotation",
                                                   range=(0.0, 180.0))
    odom_degenerate_corners_translation: float = param(0.005, "Odom/DegenerateCorners: the corners' step is taken "
                                                      "only where it and the dense estimate's differ by more than "
                                                      "this (m) along the direction (elsewhere the dense one is "
                                                      "kept: the corners' forward steps come out about 5 % short)",
                                                      key="Odom/DegenerateCornersTranslation", range=(0.0, None))
    odom_degenerate_step_constraint: float = param(0.02, "Odom/DegenerateStepCheck: how well (0-1, as "
                                                   "Odom/MinPlanarConstraint) the frame's surfaces must "
                                                   "constrain the keyframe's unconstrained direction (a wall "
                                                   "in range at the end of a corridor)",
                                                   key="Odom/DegenerateStepConstraint", range=(0.0, 1.0))
    odom_planar_fallback: float = param(0.01, "where every registration failed, a point-to-plane step in the "
                                        "floor plane (x, y, yaw) with a prior of this weight toward the motion "
                                        "guess (per correspondence, 1/m²) is the last try before a loss: one "
                                        "plain wall fixes the heading and the distance to it, the prior the "
                                        "slide along it (0: off)", key="Odom/PlanarFallback", range=(0.0, 1.0))
    odom_planar_fallback_arc: bool = param(True, "Odom/PlanarFallback's prior is the last frame-to-frame step "
                                           "moved onto the arc of a differential drive (y = x tan(yaw / 2)), "
                                           "not the constant-velocity guess: a sideways step learnt from "
                                           "frames it placed is not carried on",
                                           absent=False, key="Odom/PlanarFallbackArc")
    odom_guess_fitness_drop: float = param(0.1, "a frame whose fitness falls this far below the previous "
                                           "frame's is registered again from standing still (the motion "
                                           "changed); the better fit wins (1 = never)",
                                           key="Odom/GuessFitnessDrop", range=(0.0, 1.0))
    odom_guess_fitness_methods: bool = param(True, "a frame still Odom/GuessFitnessDrop below the previous "
                                             "frame's after the retry from standing still is registered with "
                                             "the other methods too, from the same start; a tightly plausible "
                                             "one that fits better by half the drop wins",
                                             absent=False, key="Odom/GuessFitnessMethods")
    odom_guess_corners: bool = param(True, "the dense registration starts from the frame-to-frame motion of the "
                                     "corners tracked from the previous frame (Odom/FeatureCheckCorners, "
                                     "Odom/FeatureCheckInliers) instead of the constant-velocity guess, where "
                                     "they give one within Odom/MaxTranslation and Odom/MaxRotation of it: a "
                                     "discrete-action robot's motion changes from one frame to the next",
                                     absent=False, key="Odom/GuessCorners")
    odom_guess_reverse: float = param(0.0, "such a frame is also registered from the last motion reversed "
                                      "when that motion turned at least this far (deg; a turn in place "
                                      "that may have changed direction); the better fit wins (0 = never; "
                                      "off: measured worse in closed loop, docs/slam.md)",
                                      key="Odom/GuessReverse", range=(0.0, 180.0))
    odom_max_out_of_plane: float = param(0.06, "6-DoF estimate off the floor plane by more than this "
                                         "(m of height, or rad of roll/pitch) is a failure",
                                         key="Odom/MaxOutOfPlane", range=(0.0, None))
    odom_min_depth_ratio: float = param(0.1, "frames with fewer valid depth pixels than this fraction "
                                        "cannot be tracked", key="Odom/MinDepthRatio", range=(0.0, 1.0))
    odom_local_keyframes: int = param(4, "when a frame does not track against its reference keyframe, "
                                      "register it against up to this many other keyframes within "
                                      "RGBD/LocalRadius of the predicted pose (nearest first) before "
                                      "declaring a loss: RGBD/MinFitness, within Odom/MaxTranslation "
                                      "and Odom/MaxRotation of the prediction, and a step the robot can "
                                      "make (Odom/MaxSpeed, Odom/MaxTurnRate) (0 = off)",
                                      key="Odom/LocalKeyframes", range=(0, 100))
    odom_feature_fallback: bool = param(True, "when no dense estimate of a frame is plausible (nor "
                                        "Odom/LocalKeyframes), estimate its motion from the previous "
                                        "frame by corners tracked with optical flow and PnP RANSAC "
                                        "(Vis/MaxFeatures corners, Vis/MinInliers, Vis/PnPReprojError), "
                                        "kept within Odom/MaxTranslation and Odom/MaxRotation of the "
                                        "prediction", key="Odom/FeatureFallback")
    odom_feature_arc: bool = param(True, "Odom/FeatureFallback solves for the forward part and the turn "
                                   "alone, along the arc of a differential drive (y = x tan(yaw / 2)), "
                                   "as with Odom/Holonomic false; false: for x, y and yaw",
                                   key="Odom/FeatureArc")
    odom_feature_depth_edge: float = param(0.0, "Odom/FeatureFallback and Odom/FeatureCheck leave out corners "
                                           "whose 5×5 neighbourhood's depths span more than this fraction of "
                                           "their own depth: an outline against what lies behind it moves "
                                           "with neither surface (0 = keep all)",
                                           key="Odom/FeatureDepthEdge", range=(0.0, 10.0))
    odom_feature_check: bool = param(True, "every tracked frame's dense estimate is checked against the "
                                     "frame-to-frame motion of Odom/FeatureFallback's corners: where the two "
                                     "differ by more than Odom/FeatureCheckTranslation or "
                                     "Odom/FeatureCheckRotation and the corners agree on at least "
                                     "Odom/FeatureCheckInliers inliers, the frame is registered again from the "
                                     "corners' motion, and takes the corners' motion if that disagrees too "
                                     "(a turn in place that the surfaces of a corridor fit as a sideways "
                                     "step)", key="Odom/FeatureCheck")
    odom_feature_check_translation: float = param(0.1, "Odom/FeatureCheck: largest difference (m) between the "
                                                  "dense and the corners' frame-to-frame step (0.1, "
                                                  "Odom/MaxTranslation: in effect the turn alone is "
                                                  "checked; the corners' forward motion is noisier than "
                                                  "the dense estimate's)",
                                                  key="Odom/FeatureCheckTranslation", range=(0.0, None))
    odom_feature_check_rotation: float = param(2.0, "Odom/FeatureCheck: largest difference (deg) between the "
                                               "dense and the corners' frame-to-frame turn",
                                               key="Odom/FeatureCheckRotation", range=(0.0, 180.0))
    odom_feature_check_photometric: bool = param(True, "Odom/FeatureCheck takes the corners' motion over the "
                                                 "dense estimate only where the view's grey values agree with "
                                                 "the keyframe's at least as well there (normalised "
                                                 "cross-correlation where the depths agree): corners on a fine "
                                                 "repeated pattern can lock one period off",
                                                 absent=False, key="Odom/FeatureCheckPhotometric")
    odom_feature_check_turn: float = param(0.0, "Odom/FeatureCheck on a frame whose corners turned at least "
                                           "Odom/FeatureCheckRotation (a turn, not noise): largest difference "
                                           "(deg) between the dense and the corners' turn, at most "
                                           "Odom/FeatureCheckRotation (0 = Odom/FeatureCheckRotation)",
                                           key="Odom/FeatureCheckTurn",
                                           range=(0.0, 180.0))
    odom_feature_check_drift: float = param(0.0, "Odom/FeatureCheck over several frames: the corners' "
                                            "frame-to-frame steps are chained from the reference keyframe, and "
                                            "where the frame's heading in the keyframe differs from the chain's "
                                            "by more than this (deg), the frame is registered again from the "
                                            "chain's pose, and takes the chain's heading if that disagrees too "
                                            "(a dense estimate that turns a fraction of a degree a frame, each "
                                            "under Odom/FeatureCheckRotation, while the robot drives straight); "
                                            "only while the chain has turned less than "
                                            "Odom/FeatureCheckRotation since the keyframe (0 = off)",
                                            key="Odom/FeatureCheckDrift", range=(0.0, 180.0))
    odom_feature_check_stall: float = param(0.05, "Odom/FeatureCheck over several frames, against a stall: where "
                                            "the chain of the corners' steps since the reference keyframe "
                                            "has moved more than this (m) and the frame's position in the "
                                            "keyframe less than half as far along it, the frame is "
                                            "registered again from the chain's pose, and takes the chain's "
                                            "position if that stalls too (a dense estimate that stands still "
                                            "while the robot drives on; the corners' steps come out up to "
                                            "20 % short, so a position check against them alone misfires); "
                                            "only while the chain has turned less than "
                                            "Odom/FeatureCheckRotation since the keyframe (0 = off)",
                                            absent=0.0, key="Odom/FeatureCheckStall", range=(0.0, 10.0))
    odom_feature_check_stall_moves: bool = param(True, "Odom/FeatureCheckStall: the frame taken to the chain's "
                                                 "position is not judged as one step from the previous frame "
                                                 "(the chain is where the frames before it were; its last step "
                                                 "is the motion guess's), only against the chain by "
                                                 "Odom/MaxTranslation and Odom/MaxRotation (off: by the time "
                                                 "the estimate is half the chain's way behind, the gap is more "
                                                 "than one frame's motion and the correction is refused)",
                                                 absent=False, key="Odom/FeatureCheckStallMoves")
    odom_guess_steady: float = param(0.05, "where the last Odom/GuessSteadyFrames steps were the same turn in "
                                     "place (within 1 cm and 0.5 deg of each other, at least 1 deg a frame, "
                                     "within 1 cm of standing) and the frame's estimate leaves the constant-velocity "
                                     "guess by more than 1 cm or 1 deg, the frame is also registered from the "
                                     "guess, and takes that registration where it stays within 1 cm and 1 deg "
                                     "of the guess and fits at most this much less (a view that matches "
                                     "itself one texture period off, where the guess is the only cue; 0 = off)",
                                     absent=0.0, key="Odom/GuessSteady", range=(0.0, 1.0))
    odom_guess_steady_frames: int = param(4, "Odom/GuessSteady: how many steps must agree",
                                          key="Odom/GuessSteadyFrames", range=(2, 100))
    odom_feature_check_corners: int = param(500, "Odom/FeatureCheck: corners tracked (the strongest, at least "
                                            "5 px apart)", key="Odom/FeatureCheckCorners", range=(3, 10000))
    odom_feature_check_inliers: int = param(50, "Odom/FeatureCheck: corners' inliers needed to overrule the "
                                            "dense estimate", key="Odom/FeatureCheckInliers", range=(3, 10000))
    odom_reset_countdown: int = param(0, "restart tracking from the last pose after this many lost "
                                      "frames (0 = stay lost until relocalised)",
                                      key="Odom/ResetCountdown", range=(0, None))
    # -- relocalisation and loop closure (appearance: ORB + PnP) ---------------------------------
    vis_max_features: int = param(500, "ORB features extracted per keyframe", key="Vis/MaxFeatures",
                                  range=(10, 10000))
    vis_min_inliers: int = param(20, "min PnP inliers to accept a relocalisation or loop",
                                 key="Vis/MinInliers", range=(3, 10000))
    vis_pnp_reprojection_error: float = param(3.0, "PnP RANSAC reprojection threshold (px)",
                                              key="Vis/PnPReprojError", range=(0.1, 100.0))
    vis_flow_win_size: int = param(15, "Lucas–Kanade window (px) of the corners tracked from frame to frame "
                                   "(Odom/FeatureFallback, Odom/FeatureCheck)", key="Vis/CorFlowWinSize",
                                   range=(3, 101))
    vis_flow_max_level: int = param(2, "pyramid levels of that tracking above the image",
                                    key="Vis/CorFlowMaxLevel", range=(0, 8))
    gftt_quality_level: float = param(0.001, "Shi–Tomasi corners tracked from frame to frame (Odom/FeatureFallback, "
                                      "Odom/FeatureCheck, Odom/GuessCorners): the weakest kept, as a share "
                                      "of the image's strongest corner response (RTAB-Map's default; at 0.01 "
                                      "a plain wall's faint texture gives too few)", key="GFTT/QualityLevel",
                                      range=(1e-6, 1.0), absent=0.01)
    index_shortlist: int = param(8, "loop and relocalisation candidates by appearance: the keyframes "
                                 "the place index of ORB descriptor chunks votes most for "
                                 "(replay/slam/places.py), this many, are matched in full (0: every "
                                 "keyframe is matched)", key="Kp/IndexShortlist", range=(0, None))
    reloc_radius: float = param(2.0, "relocalise densely against keyframes within this distance of the "
                                "last good pose (m)", key="RGBD/LocalRadius", range=(0.0, None))
    reloc_max_speed: float = param(0.5, "a relocalisation farther from the last good pose than this speed "
                                   "(m/s) times the time lost, plus 5 cm, is rejected",
                                   key="RGBD/RelocMaxSpeed", range=(0.0, None))
    reloc_max_turn_rate: float = param(60.0, "a relocalisation turned from the last good pose by more than "
                                       "this rate (deg/s) times the time lost, plus 10°, is rejected",
                                       key="RGBD/RelocMaxTurnRate", range=(0.0, None))
    reloc_appearance_turn: float = param(45.0, "a relocalisation whose heading the time lost does not bound "
                                         "to this (deg: 10° plus RGBD/RelocMaxTurnRate times the time "
                                         "lost) must be confirmed by appearance: ORB + PnP against the "
                                         "keyframe within 0.3 m and 10° of the registration (180: never)",
                                         key="RGBD/RelocAppearanceTurn", range=(0.0, 180.0))
    reloc_photometric: float = param(0.0, "a relocalisation that RGBD/RelocAppearanceTurn asks to confirm by "
                                     "appearance and whose view ORB + PnP cannot solve is confirmed when the grey "
                                     "values of the two views, warped by the dense result, correlate at least this "
                                     "much (normalised cross-correlation; 0 = never)",
                                     key="RGBD/RelocPhotometric", range=(0.0, 1.0))
    reloc_max_candidates: int = param(4, "keyframes tried per lost frame (nearest first, then by "
                                      "appearance)", key="RGBD/MaxLocalRetrieved", range=(1, 100))
    reloc_min_fitness: float = param(0.65, "dense registration fitness needed to accept a "
                                     "relocalisation or a loop", key="RGBD/MinFitness", range=(0.0, 1.0))
    proximity_by_space: bool = param(True, "look for loop closures near the current pose",
                                     key="RGBD/ProximityBySpace")
    proximity_max_distance: float = param(1.0, "loop candidates within this distance of the new "
                                          "keyframe (m)", key="RGBD/ProximityPathMaxDistance",
                                          range=(0.0, None))
    proximity_angle: float = param(30.0, "loop candidates within this heading difference (deg)",
                                   key="RGBD/ProximityAngle", range=(0.0, 180.0))
    proximity_min_age: int = param(15, "loop candidates are at least this many keyframes older",
                                   key="RGBD/ProximityMinAge", range=(1, None))
    loop_max_correction: float = param(0.03, "max loop correction per metre travelled since the "
                                       "candidate (drift budget)", key="RGBD/LoopMaxCorrection",
                                       range=(0.0, None))
    optimize_max_error: float = param(3.0, "reject loop closures whose graph error exceeds this many "
                                      "standard deviations", key="RGBD/OptimizeMaxError",
                                      range=(0.0, None))
    loop_by_appearance: bool = param(True, "also look for loop closures by appearance among all older "
                                     "keyframes (ORB matches, PnP, then dense registration), wherever the "
                                     "estimate puts them", key="RGBD/LoopByAppearance")
    loop_consistency: int = param(2, "an appearance loop is closed only when this many successive loop "
                                  "detections (at most one detection apart) each find one whose map "
                                  "correction agrees with the others within RGBD/LoopConsistencyTranslation "
                                  "and RGBD/LoopConsistencyRotation; all of them are then closed together "
                                  "(1: each at once)", key="RGBD/LoopConsistency", range=(1, 10))
    loop_consistency_translation: float = param(0.3, "agreement of two appearance loops' map corrections, "
                                                "compared at the newer keyframe (m)",
                                                key="RGBD/LoopConsistencyTranslation", range=(0.0, None))
    loop_consistency_rotation: float = param(5.0, "agreement of two appearance loops' map corrections in "
                                             "heading (deg)", key="RGBD/LoopConsistencyRotation",
                                             range=(0.0, 180.0))
    loop_consistency_reverse: str = param("first", "RGBD/LoopConsistency's reverse registration (the old "
                                          "keyframe's view against the new one must give the inverse "
                                          "transform): asked of each appearance loop (each), or only of "
                                          "the first of those it joins (first): a later view's loop that "
                                          "agrees with a pending confirmed one closes it without its own",
                                          key="RGBD/LoopConsistencyReverse", choices=("each", "first"))
    loop_degenerate_budget: bool = param(True, "an appearance loop between views that leave one direction "
                                         "of planar motion unconstrained (Odom/MinPlanarConstraint: a "
                                         "corridor seen along its length) moves the map along that "
                                         "direction by no more than a proximity loop may (0.05 m + "
                                         "RGBD/LoopMaxCorrection per metre travelled): beyond it the loop "
                                         "keeps the estimate's offset along it, and measures the rest",
                                         absent=False, key="RGBD/LoopDegenerateBudget")
    loop_switches_relocalisation: bool = param(True, "appearance loops confirmed by RGBD/LoopConsistency "
                                               "(2 or more) that the graph cannot hold may switch off "
                                               "one relocalisation between their ends (of the newest "
                                               "three, the newest that lets the graph hold every other "
                                               "measured edge): it becomes a restart edge",
                                               key="RGBD/LoopSwitchesRelocalisation")
    loop_closure: bool = param(True, "detect loops and optimise the pose graph",
                               key="RGBD/LoopClosure")
    detection_rate: float = param(1.0, "map update rate (Hz, simulated time)",
                                  key="Rtabmap/DetectionRate", range=(0.01, 100.0))
    detection_thread: bool = param(True, "the loop detection of a map update runs on a second thread "
                                   "beside the next frame's tracking registrations, as RTAB-Map's "
                                   "mapping runs beside its odometry; a loop it closes moves the pose "
                                   "from that next frame on, and the map from the next map update "
                                   "(false: both on the update's own frame)",
                                   absent=False, key="Rtabmap/DetectionThread")
    # -- occupancy grid --------------------------------------------------------------------------
    grid_cell_size: float = param(0.05, "occupancy grid cell size (m)", key="Grid/CellSize",
                                  range=(0.01, 1.0))
    grid_range_max: float = param(5.0, "max depth used for the grid (m; RTAB-Map's default: 4 m "
                                  "left the largest flats less explored, docs/agent.md)",
                                  key="Grid/RangeMax", range=(0.1, 50.0))
    grid_range_min: float = param(0.1, "min depth used for the grid (m)", key="Grid/RangeMin",
                                  range=(0.0, 10.0))
    grid_max_obstacle_height: float = param(1.4, "points above this height (m) are not obstacles",
                                            key="Grid/MaxObstacleHeight", range=(0.0, 10.0))
    grid_min_obstacle_height: float = param(0.05, "points below this height (m) are floor",
                                            key="Grid/MinGroundHeight", range=(-1.0, 10.0))
    grid_ray_tracing: bool = param(True, "clear free space along rays", key="Grid/RayTracing")
    grid_ray_stop: bool = param(True, "a ray clears free space only up to the first of its scan's "
                                "obstacle cells it crosses: a wall seen over a sofa lower than the "
                                "camera does not clear the sofa's cells, whose own rays fell in the "
                                "neighbouring bearing bins (false: up to the ray's end)",
                                absent=False, key="Grid/RayTracingStopAtObstacles")
    grid_decimation: int = param(2, "use every n-th depth pixel per axis for the grid",
                                 key="Grid/DepthDecimation", range=(1, 16))
    grid_depth_edge_step: float = param(0.0, "depth pixels that differ from a neighbour's (at Grid/DepthDecimation) "
                                        "by more than this fraction of their depth are left out of the grid: "
                                        "blurred or flying pixels at depth edges (0 = off)",
                                        key="Grid/DepthEdgeStep", range=(0.0, 10.0))
    grid_occupied_ratio: float = param(0.1, "a cell seen occupied k times and free f times is occupied "
                                       "when k >= ratio * f", key="Grid/OccupiedRatio",
                                       range=(0.0, None))


# SLAM defaults of the monocular mode, applied under the
# configuration file and --set overrides (which win) in a monocular session, and in a replay
# on network depth of a log recorded with RGB-D.
# Predicted depth is off by a few per cent from frame to frame, and the RGB-D defaults assume
# millimetres (docs/depth.md, "Monocular mode", has the measurements):
# - registration: Open3D rejects pixel pairs whose depths differ by more than 7 cm, which
#   predicted depth at 3 m exceeds, and turning in place was then lost; point-to-plane
#   aligns the network's smooth surfaces, intensity aligns the image itself.
# - grid: a floor point whose depth is short by a fraction e is placed e × mount_height above
#   the floor (0.05 m at 4 % with the camera at 1.25 m), so at RGB-D's floor band the floor
#   fills with obstacles (tools/mono_floor.py measures the rate).
# - Odom/FeatureCheck: the corners' forward motion is noisier than the photometric alignment's;
#   planar_intensity with the check drifted 12.3 cm over a 1 m drive on sensor depth, 0.8 cm
#   without (tests/test_slam_tracking.py), and corners lifted by predicted depth are worse.
MONO_DEFAULTS = {
    "Odom/Strategy": "planar_intensity",
    "Odom/DepthOutlierTrunc": 0.3,
    "Odom/DepthHuberDelta": 0.2,
    "Grid/MinGroundHeight": 0.3,
    "Grid/OccupiedRatio": 1.0,
    "Grid/DepthEdgeStep": 0.1,
    "Odom/FeatureCheck": False,
    # predicted depth's floor and obstacle rates were measured within 4 m (tools/mono_floor.py,
    # docs/depth.md); the RGB-D default went to 5 m after (docs/agent.md)
    "Grid/RangeMax": 4.0,
}


def mono_overrides(prefix: str = "") -> list[str]:
    """:data:`MONO_DEFAULTS` as override strings (``prefix`` ``slam.`` for the recorder's tree)."""
    return [f"{prefix}{k}={str(v).lower() if isinstance(v, bool) else repr(v)}" for k, v in MONO_DEFAULTS.items()]
