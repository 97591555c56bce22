"""The ``isam2`` and ``batch`` backends: one GTSAM factor graph over the shared epochs, models and alignment.

Frame
    A local-level **NED** frame ``t`` fixed to the Earth at the alignment position (:func:`fgnav.models.world.local_ned`;
    GTSAM navigation frame, ``PreintegrationCombinedParams`` with gravity pointing +z). Because ``t`` is Earth-fixed,
    velocities are Earth-relative and the Earth rate enters the preintegration through ``setOmegaCoriolis(ω_ie^t)``
    (rotation of the frame and the Coriolis term, first order). Gravity is NOT taken as constant: every keyframe
    interval gets its own parameters with the gravity vector (J2 gravitation + centrifugal,
    :func:`fgnav.frames.gravity_ecef`) at the interval's start position expressed in ``t`` — over 5 km the direction
    of gravity in a fixed tangent frame turns by 0.8 mrad (7.7 mm/s² horizontal), which a constant gravity would
    book as accelerometer bias.
Keyframes
    One per epoch of the shared stream (:func:`fgnav.models.stream.iter_epochs`: GNSS fixes and constraint slots);
    where epochs are sparser than ``graph.keyframe_rate_hz`` extra keyframes (no measurements) are inserted.
    Variables per keyframe k: ``x_k`` Pose3 (R_t_b, p_t of the IMU), ``v_k`` velocity in ``t``, ``b_k`` IMU bias
    (accel, gyro); with scale factors also ``s_k`` and ``e_k`` (below). Optional ``l0``: the GNSS lever arm
    (``aiding.gnss.estimate_lever_arm``).
Factors
    - ``CombinedImuFactor`` (bias random walk with density 2σ²/τ of the configured Gauss-Markov bias). IMU rows are
      mean rates over their interval (fgnav convention); the specific force is rotation-compensated to the interval
      mid-point, f + ½ Δθ × f (thesis mechanization step 4), because GTSAM rotates each sample with the attitude at
      the start of the sample interval.
    - GNSS position with lever arm ``GPSFactorArm`` (error p + R l − z), or ``GPSFactorArmCalib`` with the lever arm
      variable; GNSS velocity: a velocity prior at the IMU after removing the lever-arm velocity R (ω_eb × l)
      (computed at the predicted state).
    - ZUPT: zero-velocity prior (gated on its normalised innovation against the predicted velocity, as the EKF
      gates every measurement: a creeping car looks still to an IMU); between two consecutive standstill keyframes
      also an identity ``BetweenFactorPose3``
      (zero displacement; with ``aiding.constraints.zaru`` also zero rotation, sigma
      ``aiding.constraints.zaru_sigma_radps`` · Δt).
    - NHC (see below), height (a translation prior whose information acts along the local up axis only), external
      heading (a rotation prior whose information acts about the local down axis only).
    - Every other registered kind (:data:`fgnav.models.registry.REGISTRY`, e.g. ``odometer``): the generic
      :func:`fgnav.backends.graph.factors.model_factor`, a Python ``CustomFactor`` on (x_k, v_k, b_k and the
      calibration variables its model depends on) whose error and Jacobians are the model's ``linearize``
      (error = −residual, world-frame perturbations mapped to the tangent spaces). It costs a Python call per
      relinearisation (the whole-graph smoothing pass calls it for every factor). An unregistered kind raises
      :class:`fgnav.models.registry.UnregisteredMeasurementError`.
    - Priors on x_0, v_0, b_0 from :func:`fgnav.ins.alignment.align` (the same initial state as the EKF).
    - Robust kernels (Huber, Cauchy) per measurement type (``aiding.policy.robust_kernel*``), and the one aiding
      policy's chi-square gate (:class:`fgnav.aiding.AidingPolicy`, ``aiding.policy.gate_probability``) on GNSS
      position and velocity and on ZUPTs against the predicted state (covariance: the previous keyframe's marginals
      carried over the interval plus the preintegration noise, cross-covariances ignored). After
      ``aiding.policy.readmit_after`` consecutive rejections of a GNSS kind the next one is accepted (as the EKF): a
      run of rejections means the state is wrong, and gating it out forever would lock the filter out. NHC, height
      and heading factors are robust-weighted, not gated (the EKF gates them too: a difference left).
Non-holonomic constraint without Python callbacks
    NHC says the NHC point c (vehicle axes R_v_b) moves along the vehicle's x axis. Between keyframes i and j the
    relative motion of the vehicle frame P = X·T (T = (R_b_v, c_b)) is P_i⁻¹P_j = T⁻¹ (X_i⁻¹ X_j) T, and its SE(3)
    logarithm (ω, ρ) is the constant twist that produces it: ρ = the NHC point's velocity in vehicle axes × Δt for
    a constant-twist (constant speed and curvature) motion. NHC is therefore ρ_y = ρ_z = 0, i.e. a
    ``BetweenFactorPose3(x_i, x_j, identity)`` (error Log(X_i⁻¹X_j)) whose square-root information is
    ``S Ad(T⁻¹) / (σ Δt)`` (S picks ρ_y, ρ_z): rotation and forward displacement stay free. Everything is C++; the
    cost per factor does not depend on the size of the graph (the Python ``CustomFactor`` alternative,
    ``graph.nhc_factor = "custom"``, receives a copy of the solver's whole Values on every call).
Scale factors (``graph.scale_factors``; ``auto`` = on when ``ekf.n_states >= 21``, the EKF's 21-state model)
    Per keyframe a variable ``s_k`` (accelerometer, gyro per-axis scale factors, error model ω̃ = b + (1 + s) ω as
    :mod:`fgnav.sim.imu`) with the prior ``imu.*_sf_sigma_ppm`` and a random walk of density 2σ²/``imu.sf_tau_s``,
    and per interval an *effective bias* ``e_k``: the rows are divided by (1 + ŝ) before preintegration, and the
    remaining scale-factor error acts as a rate-proportional bias, mapped into the preintegrated measurement through
    its bias Jacobian (``ImuFactor`` on ``e_k`` plus a linear factor tying ``e_k`` to ``b_{k-1}`` and ``s_{k-1}``;
    see :meth:`GraphNavigator._imu_factors_sf`). All C++; about 2-3x the cost per keyframe, flat with length.
Innovations
    ``Solution.innovations`` holds the causal pass's pre-update innovations with the EKF's columns: the shared
    model's ``z − h`` at the predicted state, in ECEF, with the predicted covariance (previous marginals carried
    over the interval plus the preintegration noise) and the measurement noise; ``accepted`` is False for gated
    fixes. With ``aiding.gnss.correlated_error`` the GNSS position's h includes the predicted error φ ĝ and S its
    covariance and its cross-covariance with the predicted position — the residual and S the gate uses.
GNSS covariance
    Position/velocity factors use the shared measurement's covariance: its NED sigmas, or with
    ``aiding.gnss.full_covariance`` the receiver's full covariance (:func:`fgnav.models.stream.full_covariances_ned`).
Time-correlated GNSS position error (``aiding.gnss.correlated_error``)
    The fixes' error is white (the covariance above) plus a first-order Gauss-Markov part g (world frame,
    steady-state Σ = diag(σ_h², σ_h², σ_v²) in NED, correlation time τ), the EKF's augmented states as graph
    variables: per fix a Point3 ``g_k`` holding the *apparent lever arm* a_k = l + R̂_kᵀ g_k, so that the GNSS
    factor is the C++ ``GPSFactorArmCalib(x_k, g_k, z)`` with error p + R a − z = p + R l + g − z (exact up to
    (R R̂ᵀ − I) g, i.e. the attitude correction times g: millimetres). The Gauss-Markov dynamics between
    consecutive fixes, g_k − φ g_j ~ N(0, (1 − φ²) Σ) with φ = exp(−Δt/τ) (exact discretisation, Groves 2013
    eq. 3.59), and the prior g ~ N(0, Σ) at the first fix of a chain are linear in a with R̂ fixed at the keyframe's
    predicted attitude: ``LinearContainerFactor`` s of exact Jacobian factors (C++, flat cost). Mode
    ``"reported"`` (Σ_k = f R_k per fix, white part (1 − f) R_k): the transition's covariance is the driving
    covariance accumulated since the previous variable, Q_jk = M_k − φ² M_j, and a chain's first variable has the
    prior N(0, M_k), M the prior-variance track advanced at every fix (:class:`fgnav.models.gnss_error.
    GmVarianceTrack`, the EKF's own).
Installation and lever arm (``estimate_mounting``, ``estimate_nhc_point``, ``estimate_lever_arm``)
    In the causal pass they are graph variables (``m0`` = T_b_v, ``l0``), jointly estimated like the EKF's extra
    states: the NHC factors of :func:`nhc_installation_factor` and the GNSS velocity factors of
    :func:`gnss_velocity_lever_factor` are Python factors, but inside the fixed-lag smoother the Values handed to
    them are bounded by the window, so their cost stays flat. The whole-graph solves (final smoothing, batch)
    replace them by C++ factors built with the current estimates (NHC between-factors; lever-compensated velocity
    priors plus the velocities' information on the lever arm as a prior on ``l0``) and alternate solve → refit
    (:class:`NhcCalibration`) ``graph.installation_iterations`` times; the installation's own uncertainty is not
    propagated there.
isam2 (filtered output)
    ``IncrementalFixedLagSmoother`` (lag ``graph.lag_s``, bounded latency) or one full ``ISAM2``
    (``graph.smoother = "full"``). After every keyframe: the estimate of the newest state and its marginal
    covariance — the real-time-style output in ``Solution.traj``.
isam2 (smoothed output)
    The fixed-lag smoother marginalizes states older than the lag, so its window cannot re-estimate a 60 s outage.
    Every factor is also kept in a full graph; each state's estimate is saved at the moment it leaves the window,
    and at the end the full graph is solved by a fresh iSAM2 (batch elimination, relinearized to convergence)
    started from those estimates; marginal covariances come from its Bayes tree. This costs one batch solve at the
    end instead of an ever-growing iSAM2 alongside the filter (measured: its latency grows 0.5 → 15 ms per epoch
    over an hour). With ``smoother = "full"`` the same convergence step runs on the incremental iSAM2 itself.
batch
    Levenberg–Marquardt over the whole graph, initialised from the causal (fixed-lag) run, ``Marginals``.
IMU-rate output (``graph.output = "imu"``; filtered, smoothed and batch alike)
    The rows are the keyframes, exactly as with ``output = "keyframe"`` (estimate and marginals; column
    ``keyframe`` True), and every IMU sample between them, integrated with GTSAM's preintegration from the
    preceding keyframe (:func:`integrate_interval`; bias and scale-factor columns carried forward from that
    keyframe). Sigmas of the
    rows between keyframes come from the covariance of the prediction: the keyframe's joint marginal P of
    (x, v, b) (:func:`joint_tangent_cov`, one ``jointMarginalCovariance`` per keyframe) through the prediction's
    Jacobians Φ = [∂nav/∂nav_k, ∂nav/∂b] plus ``preintMeasCov`` Q — the covariance the IMU factor itself assigns,
    so that the row just before a measurement-free keyframe carries that keyframe's marginal. It is evaluated
    at sigma nodes every :data:`SIGMA_NODE_S` (and at the interval's end) in the loop that integrates the IMU,
    and the sigmas are interpolated linearly between nodes. Filtered rows use the causal marginal (a causal
    prediction; the row just before a keyframe is its pre-update prediction). Smoothed and batch rows integrate
    from the smoothed keyframe and end on the next one (:func:`_imu_rate_smoothed`); their sigmas are the
    fixed-interval combination of the two neighbouring smoothed keyframes: the conditional of the state between
    two keyframes given both (no measurement acts in between) averaged over their joint smoothed marginal
    (:func:`bridge_cov`; ``preintMeasCov`` mapped into the NavState tangent, :func:`preint_cov_to_tangent`), and
    their states that conditional's mean (the bridge gain times the end mismatch, interpolated between nodes).
Failures
    IMU values are checked first (:func:`fgnav.schema.check_imu_for_run`: non-finite values are an
    :class:`fgnav.schema.InputError` naming the column and row; gaps longer than ``schema.IMU_BRIDGE_MAX_S`` an
    :class:`fgnav.schema.InputWarning`; they are bridged by the next row's mean rate inside the preintegration).
    GTSAM's "indeterminant linear system" errors become :class:`GraphSolverError` naming the variable (``x12``) and
    its time. In the final smoothing and batch solve a failure near a variable is recovered once by adding a weak
    prior on it (reported in ``info["recovered"]``).
Divergence and re-initialisation (the EKF's rules and constants, :mod:`fgnav.aiding.policy`)
    Divergence = an IMU step longer than ``REINIT_GAP_S`` (too long to bridge), a non-finite or exploding marginal
    covariance of the newest state (position σ > ``DIVERGED_POS_SIGMA_M``, velocity σ > ``DIVERGED_VEL_SIGMA_MPS``)
    or a GNSS re-admission that no covariance scale up to ``INFLATE_MAX`` explains (an explained re-admission
    replaces the keyframe's IMU link by priors on the predicted state with λ × its predicted covariance,
    :meth:`~fgnav.backends.graph.measurements.MeasurementFactors._weaken_link`, and is no lock-out; with the
    lever-arm variable, where no scaling is done, a second gate-run reset within ``DIVERGENCE_WINDOW_S`` of the
    first). Runs of implausible fixes never reach the graph (:mod:`fgnav.aiding.fix_screen`). Then the backend warns
    (:class:`fgnav.aiding.DivergenceWarning`), re-aligns with :func:`fgnav.ins.alignment.align` on the data
    after the event only, and starts a new chain: the next keyframe sits at the new alignment time with priors on
    x, v, b (and s) from it and no IMU/NHC/ZUPT factor to the old chain (the installation and lever-arm variables
    stay shared). Epochs before the new alignment produce no keyframe. The whole-graph solves treat the chains as
    disconnected components, each with its own priors. Counted in ``info["reinitialisations"]`` (details in
    ``info["divergences"]``); output rows from the last GNSS fix that passed the gate before a gate-run reset or a
    divergence up to that event are marked ``valid = False`` (``info["invalid_intervals_s"]``), filtered and
    smoothed alike.
Graceful stop
    The driver (:class:`fgnav.backends.api.Driver`) polls :func:`fgnav.runctl.stop_requested` every
    :data:`fgnav.backends.api.STOP_CHECK_EPOCHS` epochs. A
    stopped run returns what exists with ``info["partial"] = True``: the filtered trajectory up to the last
    processed keyframe. The whole-graph solve is skipped (it can take minutes on a long log, and a stop asks for
    the results now): ``isam2`` has no ``smoothed`` solution, ``batch`` returns the causal filtered trajectory
    (``info["partial_output"]`` says which).
Package layout
    :mod:`.frame` the local frame; :mod:`.factors` noise models and custom factors; :mod:`.installation` the NHC
    installation fit; :mod:`.measurements` the measurement factors, gating and innovations; :mod:`.navigator`
    :class:`GraphNavigator`, the causal pass one epoch at a time (``begin`` / ``next_epoch`` / ``push`` / ``end``);
    :mod:`.smoothing` the whole-graph solves; :mod:`.covariance` the IMU-rate covariances; :mod:`.output` rows and
    info; :mod:`.estimator` :class:`GraphEstimator` (the step API of :mod:`fgnav.backends.api`), :func:`run_isam2`,
    :func:`run_batch`; :mod:`.state` constants and the records of the causal pass.
"""

from .covariance import bridge_cov, integrate_interval, joint_tangent_cov, preint_cov_to_tangent
from .estimator import GraphEstimator, online_estimator, run_batch, run_isam2
from .factors import gnss_velocity_lever_factor, nhc_installation_factor, nhc_sqrt_information
from .frame import LocalFrame
from .installation import NhcCalibration
from .navigator import GraphNavigator
from .output import filtered_rows, trajectory_frame
from .smoothing import _with_recovery
from .state import INNOVATION_COLUMNS, SIGMA_NODE_S, GraphSolverError

__all__ = ["run_isam2", "run_batch", "GraphEstimator", "online_estimator", "GraphNavigator", "GraphSolverError", "LocalFrame",
           "NhcCalibration", "nhc_sqrt_information", "nhc_installation_factor", "gnss_velocity_lever_factor",
           "trajectory_frame", "filtered_rows", "joint_tangent_cov", "integrate_interval", "preint_cov_to_tangent",
           "bridge_cov", "INNOVATION_COLUMNS", "SIGMA_NODE_S", "_with_recovery"]
