"""
Every perception parameter in one typed config (Table I of the paper plus ours).

Loaded from ``config/perception.yaml`` (the same file the node reads) with
``PerceptionConfig.from_yaml(path)``; the node declares each leaf as a ROS parameter with the
dotted name (``clustering.n_components_max``) and the description given here.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ellipsoid_common.config_io import describe, from_ros_params_yaml, validate_fields
from ellipsoid_perception.association import AssociationConfig
from ellipsoid_perception.occupancy import EvidenceConfig
from ellipsoid_perception.registration_noise import RegistrationFitConfig
from ellipsoid_perception.rigid_model import MotionModelConfig
from ellipsoid_perception.track_continuation import ContinuationConfig

CLUSTERING_METHODS = ('vbgmm', 'spectral', 'dbscan', 'affinity', 'kmeans', 'meanshift',
                      'hierarchical')
VBGMM_BACKENDS = ('fast', 'sklearn')
VBGMM_INITS = ('fast_kmeans', 'sklearn_kmeans')
LINKAGES = ('ward', 'complete', 'average', 'single')
MVEE_VARIANTS = ('away-steps', 'plain')
UNION_SOLVERS = ('clarabel', 'cvxpy')
KALMAN_IMPLEMENTATIONS = ('batch', 'filterpy')
# Where perception_node gets a cloud frame's pose: 'auto' = tf2 when tf2_ros is importable.
FRAME_SOURCES = ('auto', 'tf', 'odometry')
SENSOR_POSE_LIMIT = 100.0   # [m or rad] largest |x|, |y|, |yaw| of a static sensor pose
MOTION_SOURCES = ('centre', 'points')
SCAN_TIME_OFFSET_LIMIT_S = 1.0   # [s] largest |scan_time_offset_s|: a scan is not older than this


@dataclass
class ClusteringConfig:
    """Which clustering runs before Khachiyan, and its knobs."""

    method: str = describe('vbgmm', 'Clustering method: ' + ', '.join(CLUSTERING_METHODS),
                           choices=CLUSTERING_METHODS)
    vbgmm_backend: str = describe(
        'fast', "VB-GMM implementation: 'fast' (vectorised numpy, warm-started) or "
        "'sklearn' (scikit-learn BayesianGaussianMixture, the paper-faithful reference)",
        choices=VBGMM_BACKENDS)
    n_components_max: int = describe(30, 'Upper bound of VB-GMM components (Table I n_ell_max)',
                                     low=1)
    weight_concentration_prior: float = describe(
        0.0, 'Dirichlet-process concentration gamma; 0 = 1/n_components_max (sklearn default)',
        low=0.0)
    covariance_prior_scale: float = describe(
        0.02, 'Isotropic covariance prior [m^2] of the Wishart; 0 = the cloud covariance '
        '(sklearn default, which blurs obstacles much smaller than the map into one component)',
        low=0.0)
    mean_precision_prior: float = describe(
        0.03, 'Precision beta0 of the Gaussian prior on component means (sklearn '
        'mean_precision_prior, default 1). The Normal-Wishart prior adds '
        'beta0 N/(beta0 + N) (mean - cloud mean)(...)^T to a component scatter, so with 1 every '
        'component far from the map centre is inflated towards it (Map-5 pluses 6 m out became '
        'one blob each); 0.03: measured to give the expected count on all five maps', above=0.0)
    init_by_object: bool = describe(
        True, 'Cold starts in two fits: a coarse fit (object_mean_precision_prior) finds the '
        'objects, k-means splits each into ~n_components_max/K pieces, and that partition '
        'starts the real fit. k-means on the whole map gives each compact obstacle (a plus) '
        'only one of the 30 centres, and the VB-GMM can only remove components')
    object_mean_precision_prior: float = describe(
        1.0, 'beta0 of the coarse object-finding fit of init_by_object (1 = sklearn default: '
        'merges the pieces of each obstacle)', above=0.0)
    object_max_points: int = describe(
        0, 'If > 0, the coarse object-finding fit of init_by_object runs on an evenly strided '
        'subsample of at most this many points (every point is then labelled by one E-step of '
        'that fit): objects are metres across, a few hundred points find them. 0 = all points',
        low=0)
    max_iter: int = describe(100, 'Maximum VB-GMM iterations per cold fit (each stage)', low=1)
    tol: float = describe(1e-3, 'VB-GMM convergence tolerance: absolute change of the lower '
                                'bound between iterations (as sklearn)', low=0.0)
    tol_per_point: float = describe(
        2e-6, 'If > 0, the fast backend stops when the lower bound changes by less than this '
        'per point [nats], i.e. tol = tol_per_point * n points, instead of the absolute tol: '
        'the bound is a sum over points, so an absolute tol asks big clouds for ever finer '
        'relative precision (20k points ran into max_iter). 2e-6 = what tol 1e-3 is at '
        "Map-1's 520 points. 0 = absolute tol (as sklearn, the reference)", low=0.0)
    warm_start: bool = describe(True, 'Start each frame from the previous frame solution')
    cold_restart_every: int = describe(
        30, 'Cold restart after this many warm frames (0 = never); a safety net besides the '
        'restarts on a poor warm fit or a changed point count. A cold Map-5 frame costs '
        '~150-200 ms, 10x a warm one (60 frames per paper map: the expected count on as many '
        'frames with 30 as with 10)', low=0)
    restart_point_iterations: int = describe(
        36000, 'If > 0, the periodic cold restart (cold_restart_every) runs in the background '
        'of the next frames instead of stalling one: each frame advances the cold fit by this '
        "budget of VB iterations x points on that frame's points (at least one iteration) "
        'while the warm fit keeps giving the labels, and the finished restart replaces the '
        "warm model. A cost budget: 36000 = 14 iterations a frame at Map-5's 2418 points "
        "(+10 ms a frame for ~15 frames instead of one 150 ms frame), 69 at Map-1's 520, so a "
        'small cloud restarts within a frame or two. Deterministic: the same frames give the '
        'same labels in a node and in-process. 0 = the whole cold fit in one frame. Restarts on '
        'a poor warm fit or a changed point count are always done at once', low=0)
    min_component_weight: float = describe(
        1e-3, 'Components with less weight are dropped as empty', low=0.0, below=1.0)
    random_state: int = describe(0, 'Seed of the clustering initialisation (deterministic)',
                                 low=0, high=2**32 - 1)
    vbgmm_init: str = describe(
        'fast_kmeans', "Cold-start init of the fast VB-GMM: 'fast_kmeans' (seeded numpy "
        "k-means++ + few Lloyd steps) or 'sklearn_kmeans' (sklearn KMeans, as the reference)",
        choices=VBGMM_INITS)
    vbgmm_init_kmeans_iter: int = describe(10, 'Lloyd iterations of the fast k-means init', low=0)
    warm_max_point_change: float = describe(
        0.2, 'Cold restart when the point count changes by more than this fraction', low=0.0)
    warm_lower_bound_margin: float = describe(
        0.5, 'Redo a warm frame cold when its lower bound per point is this much below the '
        "previous frame's [nats/point]", low=0.0)
    n_clusters: int = describe(6, 'Cluster count for baselines that need one '
                                  '(spectral, kmeans, hierarchical)', low=1)
    dbscan_eps: float = describe(0.5, 'DBSCAN neighbourhood radius [m]', above=0.0)
    dbscan_min_samples: int = describe(3, 'DBSCAN core-point neighbour count', low=1)
    meanshift_bandwidth: float = describe(0.0, 'Mean-shift bandwidth [m]; 0 = estimated', low=0.0)
    affinity_damping: float = describe(0.9, 'Affinity propagation damping in [0.5, 1)',
                                       low=0.5, below=1.0)
    hierarchical_linkage: str = describe('ward', 'Hierarchical linkage: ward, complete, '
                                                 'average, single', choices=LINKAGES)


@dataclass
class SegmentationConfig:
    """
    Range-adaptive segments before clustering (ellipsoid_perception/segmentation.py).

    Points closer than the gap a laser leaves between neighbouring returns of one surface at
    that range are one segment; the clustering and the ellipses then never span two segments.
    """

    enabled: bool = describe(
        False, 'Split the points into range-adaptive connected segments first and cluster each '
        'on its own, so no ellipse bridges a gap wider than the beam spacing at that range '
        '(a person next to a wall). Needs the sensor position (the front end passes it); '
        'frames without one are not segmented. False = one clustering of all points (the '
        'paper, map sensing)')
    beam_spacing_deg: float = describe(
        0.0, 'Angle between neighbouring beams [deg]; 0 = estimated per frame as the median '
        'step between the sorted bearings of its points (returns of one surface come from '
        'neighbouring beams)', low=0.0, high=45.0)
    max_incidence_deg: float = describe(
        65.0, 'Steepest incidence [deg] (beam to surface normal) at which a surface is still '
        'one segment: its returns are range x beam spacing / cos(incidence) apart. Steeper '
        'views of a surface fall into pieces (which the refinement may merge again)',
        low=0.0, below=90.0)
    grazing_incidence_deg: float = describe(
        0.0, 'Up to this incidence [deg] a wider gap is still bridged where the points on both '
        'sides are as sparse as it (spacing_growth): the returns of a surface seen at a grazing '
        'angle, whose spacing grows steadily along it. A dense object never links across a '
        'gap wider than its own spacing this way, so a person in front of a wall stays apart. '
        '0 = off (only max_incidence_deg)', low=0.0, below=90.0)
    spacing_growth: float = describe(
        1.5, 'With grazing_incidence_deg: a gap is bridged when it is at most this times the '
        'nearest-neighbour spacing of both its ends (plus noise). Along one surface neighbouring '
        'gaps differ by 1 + beam spacing x tan(incidence), 1.2 at 85 deg and 1 degree beams',
        low=1.0, high=10.0)
    range_noise_m: float = describe(
        0.01, 'Range noise std of the laser [m]; a gap may be 3 sqrt(2) times this wider',
        low=0.0, high=1.0)
    min_gap_m: float = describe(
        0.0, 'Gaps up to this [m] are always bridged, whatever the range', low=0.0, high=5.0)
    min_points_to_cluster: int = describe(
        6, 'Segments with fewer points are one cluster (one ellipse) without the mixture: a '
        '2-D Gaussian mixture has nothing to split in a handful of returns', low=1)
    single_extent_m: float = describe(
        1.0, 'Segments no longer than this [m] (bounding-box diagonal) are one ellipse without '
        'the mixture: a person, a chair, a post; one ellipse over a piece this size hides '
        'little free space, and a mixture cutting it into pieces that change frame to frame '
        'only breaks its track. Longer segments (walls, corners) are split by the VB-GMM',
        low=0.0)
    part_gap_m: float = describe(
        0.0, 'Segments no longer than single_extent_m that are this close [m] are one segment: '
        'the parts of one small object, like the two legs of a walking person at the height of '
        'a laser (apart by up to a stride). A longer segment (a wall) never joins a neighbour '
        'beyond the beam-spacing gap, so a person next to a wall stays apart. 0 = off',
        low=0.0, high=5.0)
    track_margin_m: float = describe(
        0.0, 'Track-guided grouping: segments most of whose points lie inside the predicted '
        'ellipse of one confirmed track, its semi-axes grown by this [m], are one segment: '
        'one tracked object seen in pieces (a rotating cross hiding its own arms, a leg a '
        'stride ahead of the other). Keep it below the gap that must stay open: a person '
        'walking 0.25 m from a wall is outside the wall ellipse grown by less, and a union '
        'is never wider than the ellipse of its track plus the margin. 0 = off',
        low=0.0, high=2.0)
    track_min_share: float = describe(
        0.5, 'With track_margin_m: the share of the points of a segment that must lie inside '
        'the grown ellipse for it to be a piece of that track', above=0.0, high=1.0)
    track_min_age: int = describe(
        2, 'With track_margin_m: only tracks matched at least this many frames guide the '
        'grouping (a one-frame track may be a piece itself)', low=1)
    tip_max_points: int = describe(
        0, 'With track_margin_m: a segment of at most this many points inside no grown '
        'ellipse but within tip_reach_scale x r2 + track_margin_m [m] of the centre of a '
        'compact track (r2 <= tip_track_max_r2_m) is a piece of that track: the one- or '
        'two-return tip of a rotating arm the track does not cover yet (it would start a track '
        'that later takes the obstacle over). A person has more returns, a wall track is not '
        'compact. 0 = off', low=0)
    tip_reach_scale: float = describe(
        2.0, 'With tip_max_points: the reach of a track for tips, in its semi-major axes r2 '
        'from its centre (2 = the whole length of what it covers, on either side: a cross or '
        'an L seen by one arm)', above=0.0, high=10.0)
    tip_track_max_r2_m: float = describe(
        1.5, 'With tip_max_points: only tracks with a semi-major axis up to this [m] take tips '
        '(an obstacle, not a wall whose reach would hold everything near it)', above=0.0)
    tip_gap_m: float = describe(
        0.0, 'With tip_max_points: a segment of at most that many points, a piece of no track, '
        'within this [m] of a bigger segment joins the cluster of its nearest point there (a '
        'far or steep surface falling into 1-3 point pieces, also before anything is tracked). '
        '0 = off', low=0.0, high=5.0)
    tip_gap_grazing: bool = describe(
        False, 'With tip_gap_m: the reach of a stray piece grows with its range to the gap a '
        'surface seen at grazing_incidence_deg leaves there (range x beam spacing / '
        'cos(grazing), 1.0 m at 5 m with 1 degree beams and 85 deg), if that is wider than '
        'tip_gap_m: the last returns of a surface seen edge-on are that far apart, so they '
        'fall off as 1-3 point pieces wherever the fixed reach ends. A 3-return piece is '
        'then one with its neighbour: at 1 degree beams a 0.4 m wide person has more returns '
        'up to ~7.5 m. False = tip_gap_m at every range')
    merge_across_segments: bool = describe(
        False, 'Let the refinement (Alg. 1) merge ellipses of different segments; False = it '
        'merges only within a segment, so no merged ellipse bridges a gap either')
    continuation: ContinuationConfig = field(default_factory=ContinuationConfig)


@dataclass
class MveeConfig:
    """Khachiyan minimum-volume enclosing ellipse per cluster."""

    tolerance: float = describe(0.05, 'Khachiyan tolerance (Table I e_khachiyan)',
                                above=0.0, below=1.0)
    max_iter: int = describe(1000, 'Khachiyan iteration cap', low=1)
    on_hull: bool = describe(True, 'Run Khachiyan on the convex hull vertices only '
                                   '(same ellipse, fewer points)')
    min_semi_axis: float = describe(0.05, 'Smallest semi-axis [m] for degenerate clusters',
                                    above=0.0)
    hull_directions: int = describe(
        32, 'With on_hull: hull vertices taken as the extreme points in this many directions '
        '(0 = every vertex via Qhull)', low=0)
    variant: str = describe(
        'away-steps', "Khachiyan variant: 'away-steps' (Wolfe-Atwood away steps, Todd & "
        'Yildirim 2007; stops when every lifted distance <= 3 (1 + tolerance), so the area is '
        "within (1 + tolerance)^1.5 of the optimum) or 'plain' (stops when the weight update "
        "norm < tolerance, Moshtagh's rule, the reference)", choices=MVEE_VARIANTS)
    vectorised: bool = describe(
        True, 'Fit all clusters of a frame in one vectorised pass (moments, hull, Khachiyan '
        'with rank-one updates of the inverse, cover); the same ellipses as the per-cluster '
        'code up to rounding. False = per-cluster preparation and Khachiyan recomputing the '
        'scatter each iteration (the reference)')
    per_set: bool = describe(False, 'Vectorised Khachiyan set by set in Python floats (each '
                             'stops on its own; ~3x faster, rounding-level differences)')


@dataclass
class RefinementConfig:
    """Alg. 1: merge ellipse pairs whose (vol_i + vol_j) / vol(OBB) passes the threshold."""

    enabled: bool = describe(True, 'Run the refinement (ellipse merging)')
    merge_threshold: float = describe(0.6, 'Merge when the volume/OBB ratio is at least this '
                                           '(Table I r_ell_threshold)', low=0.0)
    solver: str = describe('clarabel', "Union SDP solver: 'clarabel' (direct API, fast) or "
                                       "'cvxpy' (cvxpy + Clarabel, reference)",
                                       choices=UNION_SOLVERS)
    max_passes: int = describe(10, 'Refinement passes until the ellipse count stops changing',
                               low=0)
    boundary_samples: int = describe(64, 'Boundary samples per ellipse for containment checks '
                                         'and the Khachiyan fallback', low=3)
    pair_prefilter: bool = describe(
        True, 'Skip the OBB search for pairs whose cheap upper bound of the ratio (convex hull '
        'area from centres and shapes) is below the threshold: the same merges, fewer OBBs. '
        'False = the OBB ratio of every pair (the reference)')
    batch_solves: bool = describe(
        True, "With solver 'clarabel': solve all merges of a pass as one block-diagonal "
        'Clarabel problem (the same optimum per pair, one set-up per pass); False = one solve '
        'per merge')
    union_fill_threshold: float = describe(
        0.58, 'Ours, not in Alg. 1: undo a merge whose union ellipse its two parts fill less than '
        'this ((area_i + area_j) / area(union)), and never try that pair again this frame. The '
        'OBB ratio alone lets a merged ellipse absorb anything inside its bounding box (a lone '
        'ellipse fills pi/4 = 0.79 of it), and on crowded scenes the merges snowballed into one '
        'ellipse over the whole scene. 0.58: just below the least-filled merge Alg. 1 makes on '
        "the paper's five maps (0.589 over 40 frames each), so none of those changes; 0 = off "
        '(Alg. 1 as the paper, the reference)', low=0.0, below=1.0)
    reuse_unions: bool = describe(
        True, "Reuse the previous frame's union of a pair that comes back congruent (same "
        'semi-axes and relative pose to reuse_tolerance: a rigid obstacle with the same '
        'partition) moved rigidly, instead of solving its SDP again; the SDP commutes with '
        'rigid motions, and containment is checked either way. False = solve every merge (the '
        'reference)')
    reuse_tolerance: float = describe(
        1e-6, 'Relative agreement of shapes and relative pose for reuse_unions (a partition '
        'that differs by one point changes them by ~1e-2)', above=0.0, below=1e-2)
    free_space_depth_m: float = describe(
        0.0, 'Ours, lidar (issue 16): undo a merge whose union ellipse the free space of this '
        "frame's beams (sensor to just before each return; needs the sensor origin) reaches "
        'deeper than this into [m] (ellipsoid_perception/free_space.py). A laser sees '
        'surfaces, so the area tests of Alg. 1 take a mostly empty ellipse of an L or a corner '
        'for a filled obstacle: on Map-5 merges joined two pluses into a 5.7 m ellipse, then '
        'the whole scene with the robot inside, and the planner drove through a plus. 0 = off '
        '(map sensing: no beams)', low=0.0)
    free_space_split_depth_m: float = describe(
        0.0, 'Ours, lidar (issue 16): bisect a cluster whose covering ellipse the free space of '
        'the beams reaches deeper than this into [m] (free_space.split_bridging): on random '
        'seed '
        '1007 one VB-GMM cluster covered most of the scene and the vehicle. Deeper than '
        'free_space_depth_m: the pieces of a split change from frame to frame and cost track '
        'ids, so only clusters far into free space are cut. 0 = off', low=0.0)
    free_space_hit_margin_m: float = describe(
        0.05, 'The last this many metres before a return are not counted free by '
        'free_space_depth_m (range noise, the thickness of the surface) [m]', low=0.0)
    free_space_split_rounds: int = describe(
        3, 'Bisection rounds of a cluster too deep in free space (free_space_split_depth_m): '
        'up to 2^rounds pieces', low=0)
    free_space_min_points: int = describe(
        3, 'A cluster is bisected (free_space_split_depth_m) only into pieces of at least '
        'about this many points: it needs twice as many', low=1)


@dataclass
class TrackerConfig:
    """Matching by feature vector [xc, yc, r1, r2, theta] and Kalman-filtered velocities."""

    match_gate: float = describe(2.0, 'Largest feature distance accepted as the same obstacle',
                                 above=0.0)
    max_missed_frames: int = describe(3, 'Drop a track after this many frames unseen', low=0)
    process_noise_accel: float = describe(1.0, 'Kalman process noise: linear accel std '
                                               '[m/s^2]', low=0.0)
    process_noise_alpha: float = describe(1.0, 'Kalman process noise: angular accel std '
                                               '[rad/s^2]', low=0.0)
    measurement_noise_pos: float = describe(0.05, 'Centre measurement noise std [m]', above=0.0)
    measurement_noise_theta: float = describe(0.05, 'Angle measurement noise std [rad]', above=0.0)
    initial_velocity_std: float = describe(10.0, 'Velocity std of a new track [m/s]', low=0.0)
    initial_omega_std: float = describe(5.0, 'Angular velocity std of a new track [rad/s]',
                                        low=0.0)
    shape_change_noise: float = describe(
        1.0, 'Position variance added to a matched track before its update, per squared '
        'change of each semi-axis since its last measurement, along that axis [m^2/m^2]. A '
        'refitted ellipse that grows or shrinks by dr shifts its centre by up to about dr '
        'without the obstacle moving (a cold VB-GMM restart does this every '
        'cold_restart_every frames); the filter then takes the shift as a jump in position, '
        'not as velocity. 0 = off (every centre shift is motion)', low=0.0)
    circular_tolerance: float = describe(
        0.1, 'Ellipses with (r2 - r1) / r2 below this have no meaningful angle: theta is '
        'neither matched nor measured', low=0.0, high=1.0)
    theta_weight: float = describe(1.0, 'Weight of the angle in the feature distance [m/rad]',
                                   low=0.0)
    publish_missed: bool = describe(False, 'Also output tracks coasting through missed frames '
                                           '(at their predicted pose)')
    kalman: str = describe(
        'batch', "Kalman filter implementation: 'batch' (the same predict/update equations as "
        "filterpy, Joseph form, on all tracks at once in numpy) or 'filterpy' (one filterpy "
        'KalmanFilter per track, the reference)', choices=KALMAN_IMPLEMENTATIONS)
    motion_source: str = describe(
        'centre', "What the Kalman filter measures: 'centre' (the paper: the ellipse centre, "
        "right when every point of an obstacle is seen) or 'points' (a laser: the track's "
        "last points registered onto this frame's, so the visible part of a wall sliding "
        'with the robot is not read as motion; ellipsoid_perception/registration.py)',
        choices=MOTION_SOURCES)
    registration_gate_m: float = describe(
        0.2, "motion_source 'points': points farther than this from any point of the other "
        'frame are left out of the registration (the ends of a sliding view) [m]; above the '
        'beam spacing at the ranges that matter plus range noise', above=0.0, high=5.0)
    registration_iterations: int = describe(
        8, "motion_source 'points': ICP iterations per start", low=1, high=100)
    registration_min_inliers: float = describe(
        0.3, "motion_source 'points': share of the last points that must pair for the motion "
             'to be measured; below, the track coasts this frame (position re-anchored to the '
             'new ellipse, velocity predicted)', low=0.0, high=1.0)
    registration_min_pairs: int = describe(
        0, "motion_source 'points': fewest of the last points that must pair for the motion "
           'to be measured; below, the track coasts as under registration_min_inliers. One '
           'or two returns have no shape: they pair with any nearby return at full inlier '
           'share, so their registration is no displacement evidence (a far sparse piece '
           'read a 0.65 m hop as 2 m/s on the Neato scan path); 0 = off', low=0, high=100)
    velocity_evidence_max_s: float = describe(
        0.0, 'displacement_measurement: a matched track with no registered displacement for '
             'longer than this [s] has its velocity reset to zero with the variance of a new '
             'track (a frame without a registration measures nothing, so a velocity would '
             'outlive its evidence); 0 = never', low=0.0, high=60.0)
    static_preference: float = describe(
        0.7, "motion_source 'points': a moving registration must cost less than this times "
             'the zero-motion one to win (along a wall motion is unobservable: stay static)',
        above=0.0, high=1.0)
    overlap_min_share: float = describe(
        0.3, "motion_source 'points': a measurement with at least this share of its points "
             "within registration_gate_m of a track's last points (moved by its prediction) "
             'matches it at cost (1 - share) x min(feature distance, match_gate), whatever its '
             "change of size or centre (a laser's clusters of one surface change shape)",
        above=0.0, high=1.0)
    registration_rotation: bool = describe(
        True, "motion_source 'points': also register the rotation (gives omega); False: "
              'translation only (omega from the ellipse angle)')
    moving_prior_speed: float = describe(
        0.0, "motion_source 'points': a track faster than this [m/s] has the registration's "
             'unobservable directions (along a straight surface) pulled toward its predicted '
             'motion instead of rest, so a moving bar keeps the motion along itself its points '
             'cannot show; slower tracks (walls) are pulled to rest; 0 = always rest', low=0.0)
    displacement_measurement: bool = describe(
        False, "motion_source 'points': after each update the track's position (re-set to "
               'the new ellipse) becomes an exact anchor (no variance, no coupling), so the '
               'next registration reads as a velocity measurement with registration_noise_m '
               '/ dt noise, and a frame without a registration measures nothing; False: as a '
               'position measurement with measurement_noise_pos (consecutive displacements '
               'taken as independent positions: the velocity soon overconfident, slow to '
               'follow) and a frame without a registration measures the prediction')
    registration_noise_m: float = describe(
        0.05, "displacement_measurement: std of one frame's registered displacement [m]",
        above=0.0, high=1.0)
    unobserved_noise_m: float = describe(
        0.0, 'displacement_measurement: std [m] added along the translation a registration '
             'cannot observe (along a straight surface, where it returns its prior) when that '
             'prior is no evidence: a track younger than rest_prior_min_age, or one faster '
             'than moving_prior_speed (its prior is its own prediction); 0 = the prior '
             'always counts as measured', low=0.0, high=100.0)
    rest_prior_min_age: int = describe(
        0, 'unobserved_noise_m: a track matched fewer frames than this has no rest prior '
           'along what its points cannot show (its motion is not known yet)', low=0,
        high=100)
    max_coast_s: float = describe(
        0.0, 'Keep an unseen track at least this long [s], even past max_missed_frames, so an '
             'obstacle hidden for a moment (a laser: another obstacle passes in front) keeps '
             'its id at any frame rate; 0 = max_missed_frames alone decides', low=0.0,
        high=60.0)
    reacquire_missed: int = describe(
        0, 'A track matched again after at least this many frames unseen gets a new '
           "track's velocity variance (keeps its id and velocity value; the first measurement "
           'then sets the velocity): after a long coast it may have been matched to another '
           'obstacle, and its old velocity would linger there; 0 = never', low=0, high=1000)
    confirm_frames: int = describe(
        1, "motion_source 'points': a new track whose points are mostly a piece of an "
           'obstacle already tracked (overlap_min_share of them near the last points of a '
           'track matched this frame) is published only once matched this many frames, so '
           "the clustering's one-frame pieces do not flicker into new ids; a track near no "
           'tracked points (a new obstacle) is published at once; 1 = publish every track',
        low=1, high=10)
    association: AssociationConfig = field(default_factory=AssociationConfig)
    registration_fit: RegistrationFitConfig = field(default_factory=RegistrationFitConfig)
    motion: MotionModelConfig = field(default_factory=MotionModelConfig)


@dataclass
class PerceptionConfig:
    """Everything ``EllipsoidPerception`` needs; defaults are the paper's Table I."""

    clustering: ClusteringConfig = field(default_factory=ClusteringConfig)
    segmentation: SegmentationConfig = field(default_factory=SegmentationConfig)
    mvee: MveeConfig = field(default_factory=MveeConfig)
    refinement: RefinementConfig = field(default_factory=RefinementConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    evidence: EvidenceConfig = field(default_factory=EvidenceConfig)
    max_points: int = describe(20000, 'Cloud size cap; larger clouds are downsampled '
                                      'deterministically', low=1)
    max_threads: int = describe(
        1, "Threads BLAS and OpenMP may use while a frame is processed (0 = the libraries' "
        'own setting); the per-frame matrices are tiny, so extra threads only spin-wait and, '
        'on a shared machine, slowed frames 5-20x (measured)', low=0)

    def validate(self) -> None:
        """Raise ``ValueError`` naming every field outside its rule (finite, range, choices)."""
        validate_fields(self)

    @classmethod
    def from_yaml(cls, path: str | Path, node_name: str = 'perception_node'
                  ) -> 'PerceptionConfig':
        """
        Load the ``ros__parameters`` of ``node_name`` from a ROS parameter file.

        The node's own settings, :class:`PerceptionNodeConfig`, may share the file.
        """
        return from_ros_params_yaml(cls, path, node_name, ignore=(PerceptionNodeConfig,))

    @classmethod
    def reference(cls) -> 'PerceptionConfig':
        """
        Return the paper-faithful reference configuration.

        sklearn VB-GMM cold every frame, cvxpy SDP per merge on every pair's OBB ratio, plain
        Khachiyan on all points per cluster, one filterpy filter per track.
        """
        config = cls()
        config.clustering.vbgmm_backend = 'sklearn'
        config.clustering.warm_start = False
        config.refinement.solver = 'cvxpy'
        config.mvee.on_hull = False
        config.mvee.variant = 'plain'
        config.mvee.vectorised = False
        config.refinement.pair_prefilter = False
        config.refinement.batch_solves = False
        config.refinement.reuse_unions = False
        config.refinement.union_fill_threshold = 0.0
        config.clustering.tol_per_point = 0.0
        config.tracker.kalman = 'filterpy'
        return config


@dataclass
class PerceptionNodeConfig:
    """``perception_node``'s own settings (topics and frames are read once at start-up)."""

    points_topic: str = describe('/obstacles/points', 'PointCloud2 input topic (start-up only)',
                                 nonempty=True)
    scan_topic: str = describe('/scan', 'LaserScan input topic, used when use_scan is true '
                                        '(start-up only)', nonempty=True)
    odom_topic: str = describe('/odom', 'Odometry used to move robot-frame clouds into the '
                                        'fixed frame (start-up only)', nonempty=True)
    ellipses_topic: str = describe('/ellipses', 'Output ellipse array topic (start-up only)',
                                   nonempty=True)
    markers_topic: str = describe('/ellipses/markers', 'Output MarkerArray topic '
                                                       '(start-up only)', nonempty=True)
    fixed_frame: str = describe('odom', 'Fixed frame of the output; clouds in it are used as '
                                        'they are', nonempty=True)
    base_frame: str = describe('base_link', "The robot frame: odometry's child frame; clouds in "
                                            'it are placed with the odometry pose',
                               nonempty=True)
    sensor_frames: list[str] = describe(
        [], 'Sensor frames on the robot known without tf2 (odometry path), each with a static '
            'pose in sensor_poses; any other frame than these, base_frame and fixed_frame is '
            'rejected as unknown_frame')
    sensor_poses: list[float] = describe(
        [], 'Static poses of sensor_frames in base_frame, flat: x [m], y [m], yaw [rad] per '
            'frame (a laser 0.1 m ahead: [0.1, 0.0, 0.0])',
        low=-SENSOR_POSE_LIMIT, high=SENSOR_POSE_LIMIT)
    frame_source: str = describe(
        'auto', "Where a cloud frame's pose at the cloud stamp comes from (start-up only): "
                "'tf' = a tf2_ros Buffer (fixed_frame <- cloud frame), 'odometry' = odometry "
                "plus sensor_poses, 'auto' = tf when tf2_ros is importable",
        choices=FRAME_SOURCES)
    tf_timeout_s: float = describe(
        0.0, 'How long a tf2 lookup may wait for the transform at the cloud stamp [s]; > 0 '
             'needs executor_threads > 1 (the listener is served by the same executor)',
        low=0.0, high=1.0)
    scan_time_offset_s: float = describe(
        0.0, 'Added to every LaserScan header stamp [s] before the pose lookup and the tracker: '
             'when the scan was really taken. Negative for a driver that stamps a scan late '
             '(at its arrival, after a whole revolution): the Neato /scan is -0.2 (docs/design.md '
             '"Sensor time offset" says how it was measured). Clouds are used as stamped',
        low=-SCAN_TIME_OFFSET_LIMIT_S, high=SCAN_TIME_OFFSET_LIMIT_S)
    use_points: bool = describe(True, 'Subscribe to the PointCloud2 topic (start-up only)')
    use_scan: bool = describe(False, 'Subscribe to the LaserScan topic (start-up only)')
    odom_buffer_length: int = describe(200, 'Odometry poses kept for the nearest-in-time lookup',
                                       low=1)
    odom_max_dt: float = describe(0.5, 'Largest |cloud stamp - odometry stamp| accepted [s]',
                                  above=0.0)
    diagnostics_period: float = describe(1.0, 'Period of /diagnostics [s] (start-up only)',
                                         above=0.0)
    executor_threads: int = describe(
        1, 'Executor threads (start-up only): 1 = SingleThreadedExecutor (a cloud arriving '
        'during a frame waits for it, nothing is lost); > 1 = MultiThreadedExecutor with inputs '
        "and processing in separate callback groups. rclpy's MultiThreadedExecutor spins while "
        'a mutually exclusive group is busy (ros2/rclpy#1223, #1452): measured here it made every '
        'perception stage ~2x slower and the lockstep demo loop 35 % slower', low=1)
    input_queue_depth: int = describe(
        1, 'Clouds (scans) the input subscription keeps during a frame (start-up only): 1 = '
        'only the newest waits; 5 (the ROS sensor-data QoS, before) made a slow perception '
        'answer the oldest queued cloud, ~5 frames behind in a loaded free run', low=1)

    def validate(self) -> None:
        """Raise ``ValueError`` on a field outside its rule, or when no input is enabled."""
        validate_fields(self)
        if not (self.use_points or self.use_scan):
            raise ValueError('at least one of use_points, use_scan must be true')
        self._validate_frames()

    def _validate_frames(self) -> None:
        """Raise ``ValueError`` unless the sensor frames are distinct, named, and posed."""
        frames = self.sensor_frames
        if len(self.sensor_poses) != 3 * len(frames):
            raise ValueError(f'sensor_poses needs 3 values (x, y, yaw) per sensor frame: '
                             f'{len(frames)} frames, {len(self.sensor_poses)} values')
        if '' in frames or len(set(frames)) != len(frames):
            raise ValueError(f'sensor_frames must be distinct non-empty names: {frames}')
        clash = {self.fixed_frame, self.base_frame} & set(frames)
        if clash or self.fixed_frame == self.base_frame:
            raise ValueError(f'fixed_frame, base_frame and sensor_frames must differ '
                             f'({self.fixed_frame!r}, {self.base_frame!r}, {frames})')

    def static_poses(self) -> dict[str, tuple[float, float, float]]:
        """Return sensor frame -> its static pose ``(x, y, yaw)`` in ``base_frame``."""
        p = [float(v) for v in self.sensor_poses]
        return {frame: (p[3 * i], p[3 * i + 1], p[3 * i + 2])
                for i, frame in enumerate(self.sensor_frames)}

    @classmethod
    def from_yaml(cls, path: str | Path, node_name: str = 'perception_node'
                  ) -> 'PerceptionNodeConfig':
        """Load the node settings from its ROS parameter file, skipping the perception ones."""
        return from_ros_params_yaml(cls, path, node_name, ignore=(PerceptionConfig,))
