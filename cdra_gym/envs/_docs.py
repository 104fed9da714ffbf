"""The documentation the CDRA envs share: the Action Space to Arguments sections of every env's
docstring (``DOC_COMMON``) and its Version History (``DOC_HISTORY``), Gymnasium's layout."""

DOC_COMMON = """
    ## Action Space

    ``Box(-1, 1, (3,), float32)``, one entry per pulley (C, B, A). Values outside [-1, 1] are
    clipped; a NaN or infinite action, one of the wrong shape, a complex one, a masked array with
    masked entries or one that is not numbers raises ``ValueError``.

    | action_mode | meaning of a_i |
    |---|---|
    | ``"rate"`` (default) | move pulley i by a_i * pulley_rate_limit (pi/16 rad per 5 ms step, Table 3) |
    | ``"position"`` | command pulley i to a_i * pulley_range (rad), reached at the rate limit |
    | ``"acceleration"`` | change pulley i's speed by a_i * accel_limit * dt (rad/s), the speed staying within the rate limit |

    That map is ``cdra_gym.physics.pulley_targets``, and the plant moves each pulley towards its
    target as ``cdra_gym.physics.realised_pulley_angles`` says. Its inverse is
    ``env.unwrapped.action_for(pulley_angles)``: the action that brings the pulleys closest to the
    given angles on this step, in the env's mode (``cdra_gym.physics.action_for``);
    ``env.unwrapped.pulley_targets_for(action)`` gives the targets an action commands.

    In ``"acceleration"`` mode the pulleys start at rest and their commanded speed is their speed
    over the last step (in the observation): it stops at the pulley range. A bounded pulley
    acceleration keeps the links on their cables (a pulley that jumps in speed throws its link
    into the backlash), whatever the policy does.

    The pulley angle always stays within +-pulley_range (pi, Table 1).

    ## Observation Space

    ``Box(float32)`` with finite bounds; values are clipped to them (only joint speeds during hard
    impacts can reach the bound). K = ``preview_length``, s = ``preview_stride``. Entries the
    plant does not model (NaN in its state and in ``info``: the joint angles, joint speeds and
    deflection of a surrogate plant) are 0 in the observation, so that it stays in the space.
    The bounds follow ``params``; with ``randomize`` each is the largest over the corners of the
    randomised box, so that no plant a reset can draw is clipped. P = max(2.5, reach + 0.1), the
    reach being 4 link_length.

    | index | entry | unit | bound |
    |---|---|---|---|
    | 0-1 | end-effector position x, y | m | +-P |
    | 2-3 | current reference r_t | m | +-P |
    | 4-5 | tracking error r_t - ee | m | +-2P |
    | 6 .. 5+2K | preview r_{t+ks} - ee for k = 1..K (x, y pairs) | m | +-2P |
    | +3 | pulley angles C, B, A | rad | +-pulley_range |
    | +3 | pulley speeds over the last step | rad/s | +-pulley_rate_limit / dt |
    | +3 | relative joint angles C, B, A | rad | +-(joint_limit + 0.1) |
    | +3 | joint speeds | rad/s | +-50 |
    | +3 | cable deflection: pulley angle minus absolute link angle | rad | +-(pulley_range + 3 joint_limit + 0.1) |

    The preview repeats the last reference point past the end.

    ## Rewards

    ``reward = reward_track + reward_smooth + reward_slip`` with

    * ``reward_track = -tracking_weight * ||r_{t+1} - ee_{t+1}||`` (error in m),
    * ``reward_smooth = -smooth_weight * ||a_t - a_{t-1}||^2`` (a in action units; a_{-1} = 0),
    * ``reward_slip = -slip_weight * n_slip``, n_slip the number of cables at their slip force in
      the step (``info["cable_at_slip"]``): a pulley that winds on while its link rests on a stop
      slips its cable, which shifts the pulley against the link for good (0 at the default weight).

    Each term is in ``info``; the reward equals their sum exactly.

    ## Starting State

    At rest with the end effector on the reference's first point: the joint angles come from the
    inverse kinematics (the home pose, all joints 0, for the paper tasks; the pose a random
    CDRA-Track-v0 reference was drawn from) and the pulleys sit at
    the angles that hold that pose with the backlash taken up against gravity;
    ``env.unwrapped.start_joint_angles`` is that pose (noise included). Opt-in and seeded
    from ``np_random``: ``init_noise`` adds uniform noise (rad) to the joint angles, and
    ``randomize`` draws ArmParams fields on every reset, each from its range: ``(low, high)``
    uniformly, ``(low, high, "log")`` log-uniformly (``RANDOMIZE_SCALES``). ``reset`` takes no
    ``options``: a non-empty dict raises ``ValueError`` naming its keys.

    ## Episode End

    Never terminated. Truncated when the reference ends, after ``len(env.unwrapped.reference) - 1``
    steps (paper tasks: 20 s, 4000 steps at the default 5 ms control_dt, 8000 at 2.5 ms); a step
    after that raises ``RuntimeError`` until reset(). A diverged simulation raises
    ``FloatingPointError``. The reference is the only source of the episode length: the ids register
    no ``max_episode_steps`` (``env.spec.max_episode_steps`` is None, and ``gym.make`` adds no
    ``TimeLimit``), so the end of the task comes as ``truncated``, which SB3 and other libraries
    treat as a time-out. ``gym.make(id, max_episode_steps=n)`` still cuts episodes shorter.

    ## Info

    After every reset and step, fresh arrays: ``ee_pos``, ``ref_pos`` (m), ``tracking_error`` (m,
    the norm), ``pulley_angles``, ``joint_angles`` (relative), ``link_angles`` (absolute) (rad),
    ``joint_velocities`` (rad/s), ``cable_tension`` (N, signed: positive turns the link
    counter-clockwise), ``time`` (s), ``step`` and the reward terms ``reward_track``,
    ``reward_smooth`` and ``reward_slip`` (0 after reset).

    Safety figures, boolean arrays of shape (3,) (joints or cables C, B, A), over the last pymunk
    step of the control step, as ``cable_tension`` is (``cdra_gym.physics.ArmState``):

    | key | True when |
    |---|---|
    | ``joint_on_stop`` | the joint's stop pushed on it, or abs(joint angle) >= joint_limit - 1e-9 rad |
    | ``cable_slack`` | neither side of the cable's deadband pulled: the whole cable carried no force (cable_tension exactly 0) |
    | ``cable_at_slip`` | the cable pulled with its slip force F = cable_max_tension (the spring at its cap) |

    Under gravity a held link rests on one edge of its deadband, so the other side is always
    slack; ``cable_slack`` means both are. After reset (no step yet) every cable is slack, as its
    tension is 0. A surrogate plant, which models neither cables nor stops, reports False.

    ## Arguments

    | argument | default | meaning |
    |---|---|---|
    | params | None | an ArmParams, or a dict of field overrides (None: Table 1 defaults) |
    | action_mode | "rate" | "rate", "position" or "acceleration" (see Action Space) |
    | accel_limit | 20.0 | pulley acceleration (rad/s^2) at a_i = 1 in "acceleration" mode |
    | render_mode | None | None, "human" or "rgb_array" |
    | preview_length | 10 | K, number of future reference points in the observation |
    | preview_stride | 10 | s, steps between preview points (10 steps = 50 ms) |
    | tracking_weight | 10.0 | weight of the tracking term, per m |
    | smooth_weight | 0.01 | weight of the action-change term |
    | slip_weight | 0.0 | penalty per cable at its slip force, per step |
    | init_noise | 0.0 | half-width (rad) of uniform noise on the initial joint angles |
    | randomize | None | dict of ArmParams field -> (low, high) drawn uniformly, or (low, high, "log") log-uniformly, on every reset (not control_dt, substeps, solver_iterations) |
    | plant | None | builds each episode's plant on reset: plant(params, joint_angles, pulley_angles) -> a ``cdra_gym.physics.Plant`` at rest there (a surrogate network, say); None: the pymunk ArmSim. The reference then need not lie in the arm's workspace, and there is no render mode |
"""

DOC_HISTORY = """
    ## Version History

    * v0: initial release.
    * v0, plant revision (cdra-gym 0.2.0): the cables are spring-dampers with the elasto-backlash
      law for any stiffness and damping (a soft cable rings; before, every cable was the paper's
      stiff overdamped limit); the mechanical energy never exceeds its start plus the pulleys' work,
      with any payload; a backlash wider than 2 x pulley_range and cables the numerics cannot hold
      raise ValueError. Results at the paper's parameters moved too (docs/leaderboard.md has them
      as now measured). The ids keep their names.
    * v0, cdra-gym 0.2.1: every task also registered in the Horizontal, SoftCable and Randomized
      worlds of ``cdra_gym.envs.presets`` (CDRA-<Task>-<World>-v0, all in ``cdra_gym.ENV_IDS``);
      ``randomize`` takes log-uniform ranges and refuses control_dt, substeps and
      solver_iterations; ``info`` gains the safety flags ``joint_on_stop``, ``cable_slack`` and
      ``cable_at_slip``; with ``randomize`` (or a longer link) the observation bounds cover every
      plant a reset can draw (before, a randomised joint limit or pulley speed was clipped without
      notice); a fixed reference is checked point by point at reset; a step after truncation raises
      ``RuntimeError``.
    * v0, cdra-gym 0.3.0: the ids register no ``max_episode_steps``; the reference alone sets the
      episode length, so a paper task at another control_dt lasts its full 20 s (before, a
      ``TimeLimit`` of 4000 steps stopped it after 10 s at control_dt 0.0025).
    * v0, cdra-gym 0.4.0: a loaded arm starts whole at any pose (before, a payload with link A
      inclined started torn: CDRA-Track-Randomized-v0 17 to 146 mm off its reference's first
      point); parameters the numerics cannot hold (``ArmParams.step_numbers``) raise ValueError at
      construction; the plant and the step are compiled (the same results to the bit, from every
      start the old code built whole); every id has a native vector env
      (``gym.make_vec(id, N, vectorization_mode="vector_entry_point")``).
    * v0, after cdra-gym 0.4.0: arguments that were changed or dropped without a word raise
      ValueError: a complex action, a masked one with masked entries, ``reset(options=...)`` with
      any key (the vector env takes only ``reset_mask``), ``substeps`` above 1000, ``task`` or
      ``world`` on a preset id, an ArmParams instance on a world that draws fields the user's
      ``randomize`` leaves; a field given in ``params`` on a Randomized id is no longer drawn (it
      was drawn over the user's value); a ``randomize`` that is not a dict raises on a preset id as
      on the others (before, a TypeError); each of the vector env's info masks is an array of its
      own; ``env.unwrapped.start_joint_angles`` is the pose a reset starts the arm at; the
      ``plant`` argument drives another plant through the same task (a surrogate network needs no
      subclass of the env).
    * v0, later: ``slip_weight`` (default 0, the reward as before) adds ``reward_slip``, a penalty
      per cable at its slip force, to the reward and to ``info``.
"""
