"""Gymnasium environments of the 2D starfish: open-loop gaits (ES) and closed loop (RL).

Each registered id is a thin subclass of an env class of :mod:`devoevo_gym.envs.base`
that builds its :class:`~devoevo_gym.robots.starfish.StarfishRobot` from its kwargs.
"""

from __future__ import annotations

from gymnasium.vector import AutoresetMode

from devoevo_gym.envs.base import ClosedLoopEnv, ClosedLoopVectorEnv, GaitEnv, GaitVectorEnv
from devoevo_gym.robots import starfish as sf
from devoevo_gym.robots.starfish import StarfishRobot


class StarfishGaitEnv(GaitEnv):
    """The paper's task: one step evaluates a whole 60 s open-loop gait.

    ## Description
    The 2D starfish of Benureau & Tani ("Morphological development at the
    evolutionary timescale") on a flat floor: a hexagonal body and six
    tentacles of 8 sections whose side springs are muscles.  The gait is
    open-loop: motor group g follows ``A_g sin(t + phi_g)``.  One ``step`` is
    one episode: the robot is dropped, settles for 3 pi s with zero command,
    then actuates until 60 s.  Made for evolution strategies.

    ## Action Space
    ``Box(0, 1, (24,), float32)``: the normalised genotype.  Gene 2g is the
    amplitude of motor group g (0..0.2), gene 2g+1 its phase (-pi..pi); group
    g = 2 j + half drives tentacle j's sections 1-4 (half 0) or 5-8 (half 1).
    Genes outside [0, 1], NaN or a wrong shape raise ``ValueError``.

    ## Observation Space
    ``Box(0, inf, (4,), float32)``: the morphology coefficients of the
    episode (relative to the adult).

    | index | meaning   | min | max |
    |-------|-----------|-----|-----|
    | 0     | size      | 0   | inf |
    | 1     | stiffness | 0   | inf |
    | 2     | mass      | 0   | inf |
    | 3     | gravity   | 0   | inf |

    ## Rewards
    The fitness: x displacement (m, rightwards positive) of the body centre
    (mean of the hexagon) from the start of actuation to 60 s.  If the
    simulation diverges, the reward is 0.0 and ``info["diverged"]`` is True.

    ## Starting State
    The robot at rest, its lowest particle 0.1 m above the floor.  Motor noise
    (independent, variance 1e-4, on every muscle at every step) is drawn from
    the env's seeded RNG, so ``reset(seed=s)`` fixes the episode.

    ## Episode End
    Every step terminates the episode.  ``info``: ``distance``, ``revolutions``
    (signed turns of the body; positive = counter-clockwise), ``rolled``
    (|revolutions| >= 2), ``finite``, ``diverged``.

    ## Arguments
    | kwarg         | default      | meaning                                   |
    |---------------|--------------|-------------------------------------------|
    | morphology    | adult        | a ``Morphology`` (or dict / 4-sequence)   |
    | motor_noise   | True         | False switches the motor noise off        |
    | episode_time  | 60.0         | episode length in s (settling included)   |
    | growth_start_size | None     | evo-devo: grow within the episode from this size (10 s) to the morphology's (40 s) |
    | render_mode   | None         | "rgb_array" or "human"                    |
    | solver        | "converged"  | the physics solver; "paper": the authors' literal 5 ms step of 5 sweeps, which creates energy in light and stiff robots (:mod:`devoevo_gym.physics.solver`) |

    ``set_morphology(m)`` changes the morphology from the next ``reset``.

    ## Vectorized environment
    ``gym.make_vec("DevoEvo/StarfishGait-v0", num_envs=N)`` simulates the N
    robots in one kernel call (:class:`StarfishGaitVectorEnv`); sub-env i of
    ``reset(seed=s)`` gives exactly the result of a single env reset with s+i.

    ## Version History
    * v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": sf.RENDER_FPS}

    def __init__(self, morphology=None, motor_noise: bool = True, episode_time: float = sf.EPISODE_TIME,
                 growth_start_size=None, render_mode=None, solver=None):
        super().__init__(StarfishRobot(solver, motor_noise, episode_time, growth_start_size), morphology,
                         render_mode)


class StarfishGaitVectorEnv(GaitVectorEnv):
    """N starfish gait episodes per ``step`` in one batched kernel call (same-step
    autoreset, ``infos`` arrays with ``final_obs``: see
    :class:`devoevo_gym.envs.base.GaitVectorEnv`).  Sub-env i of ``reset(seed=s)``
    reproduces a single :class:`StarfishGaitEnv` reset with seed s+i.  The kwargs
    are :class:`StarfishGaitEnv`'s, without rendering.
    """

    metadata = {"render_modes": [], "render_fps": sf.RENDER_FPS, "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, num_envs: int = 1, morphology=None, motor_noise: bool = True,
                 episode_time: float = sf.EPISODE_TIME, growth_start_size=None, render_mode=None, solver=None):
        super().__init__(StarfishRobot(solver, motor_noise, episode_time, growth_start_size), num_envs,
                         morphology, render_mode)


class StarfishEnv(ClosedLoopEnv):
    """Closed-loop control of the starfish, for reinforcement learning.

    ## Description
    The starfish of :class:`StarfishGaitEnv`, driven step by step: each
    ``step`` holds 12 motor-group commands for ``frame_skip`` physics steps
    (0.005 s each).  ``reset`` drops the robot and lets it settle for 3 pi s.

    ## Action Space
    ``Box(-1, 1, (12,), float32)``: one command per motor group (ordered as
    the gait env's groups), scaled to +-0.2 (the muscles' rest-length change).
    Values outside the box are clipped; NaN/inf or a wrong shape raise
    ``ValueError``.  Motor noise is added to every muscle at every step.

    ## Observation Space
    ``Box(-inf, inf, (436,), float32)``, in the body frame (origin at the
    body centre, x axis along the body angle):

    | index     | meaning                                              |
    |-----------|------------------------------------------------------|
    | 0-107     | x of particles 0..107 relative to the centre (m)     |
    | 108-215   | y of particles relative to the centre (m)            |
    | 216-323   | x velocity of the particles, body frame (m/s)        |
    | 324-431   | y velocity of the particles, body frame (m/s)        |
    | 432, 433  | sin and cos of the body angle                        |
    | 434       | body angular velocity (rad/s) over the last step     |
    | 435       | time since actuation started / 50.58 s (0 to 1)      |

    Particle order: hexagon 0-5, then each tentacle's section pairs and tip
    (see :mod:`devoevo_gym.robots.starfish`).

    ## Rewards
    The body centre's x progress (m) during the step.  0.0 if the simulation
    diverges.

    ## Episode End
    Truncated at 60 s after the drop (1012 steps at ``frame_skip`` 10; the
    last step is shorter).  Terminated, with ``info["diverged"]``, if the
    simulation diverges.  ``info``: ``distance`` and ``revolutions`` since the
    start of actuation, ``diverged``.

    ## Arguments
    | kwarg       | default | meaning                                 |
    |-------------|---------|-----------------------------------------|
    | morphology  | adult   | the starting morphology                 |
    | frame_skip  | 10      | control steps (5 ms) per env step       |
    | motor_noise | True    | False switches the motor noise off      |
    | render_mode | None    | "rgb_array" or "human"                  |
    | solver      | "converged" | or "paper", as for StarfishGait-v0  |

    ## Vectorized environment
    :class:`StarfishVectorEnv` (``gym.make_vec``): all sub-envs in one kernel
    call per step, next-step (default) or same-step autoreset; ``infos`` holds
    the same keys as arrays.

    ## Version History
    * v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": sf.RENDER_FPS}

    def __init__(self, morphology=None, frame_skip: int = 10, motor_noise: bool = True, render_mode=None,
                 solver=None):
        super().__init__(StarfishRobot(solver, motor_noise), morphology, frame_skip, render_mode)


class StarfishVectorEnv(ClosedLoopVectorEnv):
    """N closed-loop starfish in one World: one kernel call per ``step``.

    Sub-env i of ``reset(seed=s)`` reproduces a single :class:`StarfishEnv`
    reset with seed s+i, bit for bit.  A sub-env that ends is reset (settled in
    a separate batch, then copied into its lane) according to
    ``autoreset_mode``: ``NEXT_STEP`` (Gymnasium's default; the next step
    resets it and ignores its action) or ``SAME_STEP`` (reset at once; the
    last observation is in ``infos["final_obs"]``, as Stable-Baselines3 expects).
    ``infos`` holds ``distance``, ``revolutions`` and ``diverged`` arrays, as the single env's ``info``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": sf.RENDER_FPS,
                "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, morphology=None, frame_skip: int = 10,
                 motor_noise: bool = True, render_mode=None, autoreset_mode=AutoresetMode.NEXT_STEP,
                 solver=None):
        super().__init__(StarfishRobot(solver, motor_noise), num_envs, morphology, frame_skip, render_mode,
                         autoreset_mode)
