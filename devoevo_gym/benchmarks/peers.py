"""The starfish episode in two general-purpose engines, for comparison.

Both build the same bodies as :func:`devoevo_gym.robots.starfish.build_body`
(same particles, springs, stiffness, damping ratio 1, friction, restitution)
and play the same open-loop gait, one robot at a time (they do not batch).

* pymunk (Chipmunk2D): small circle bodies, one ``DampedSpring`` per spring,
  node-node collisions filtered out, a thick floor (radius 50 m) so that fast
  nodes cannot tunnel through it.
* Box2D (the ``box2d`` wheel, 2.3): ``b2DistanceJoint`` with frequency and
  damping ratio, i.e. Catto's soft constraints, like our engine.

    python -m devoevo_gym.benchmarks.peers [--substeps N] [--seed S]   # one episode in each

Both are optional (``pip install 'devoevo-gym[bench]'``) and imported only
when an episode runs.  :mod:`devoevo_gym.benchmarks.engine` times them against
our engine.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from devoevo_gym.morphology import Morphology
from devoevo_gym.robots import starfish as sf

NODE_RADIUS = 0.1


def _gait_commands(genotype):
    amplitude, phase = sf.decode(genotype)
    return amplitude[0], phase[0]


def _muscle_rests(t, amplitude, phase, h, rng):
    alpha = np.zeros(sf.N_GROUPS) if t < sf.SETTLE_TIME else amplitude * np.sin(t - sf.SETTLE_TIME + phase)
    command = alpha[sf.MUSCLE_GROUPS] + rng.normal(0.0, sf.MOTOR_NOISE_STD, sf.N_MUSCLES)
    return h * (1.0 + sf.MUSCLE_SIGNS * command)


def _damping(k, mass=sf.NODE_MASS):
    reduced = mass / 2
    return 2.0 * reduced * math.sqrt(k / reduced)


STRAIN_EVERY = 100  # steps between samples of the rigid springs' strain


def rigid_strain(positions, springs, rest):
    """Largest relative length error of the rigid springs (inf if not finite)."""
    lengths = np.linalg.norm(positions[springs[sf.RIGID, 1]] - positions[springs[sf.RIGID, 0]], axis=1)
    strain = np.abs(lengths / rest[sf.RIGID] - 1)
    return float(strain.max()) if np.isfinite(strain).all() else float("inf")


def _play(genotype, body, rng, nodes, set_rest, advance) -> dict:
    """The episode loop shared by both peers: gait, settling, fitness, worst rigid strain."""
    amplitude, phase = _gait_commands(genotype)
    x0, worst = None, 0.0
    for step in range(sf.EPISODE_STEPS):
        if step == sf.SETTLE_STEPS:
            x0 = np.mean([nodes[i].position.x for i in sf.HEXAGON])
        for m, r in zip(sf.MUSCLE_SPRINGS, _muscle_rests(step * sf.DT, amplitude, phase, sf.SECTION_HEIGHT, rng)):
            set_rest(m, float(r))
        advance()
        if step % STRAIN_EVERY == 0:
            pos = np.array([[n.position.x, n.position.y] for n in nodes])
            worst = max(worst, rigid_strain(pos, body.springs, body.rest))
    x1 = np.mean([nodes[i].position.x for i in sf.HEXAGON])
    finite = bool(np.isfinite(x1) and np.isfinite(worst))
    return {"fitness": float(x1 - x0) if finite else float("nan"), "max_rigid_strain": worst, "finite": finite}


def run_pymunk(genotype, substeps: int = 3, seed: int = 0) -> dict:
    """One 60 s episode in pymunk; returns fitness and the worst rigid strain."""
    import pymunk

    body = sf.build_body(Morphology())
    rng = np.random.default_rng(seed)
    space = pymunk.Space()
    space.gravity = (0.0, -sf.GRAVITY)
    floor = pymunk.Segment(space.static_body, (-1e5, -50.0), (1e5, -50.0), 50.0)
    floor.friction, floor.elasticity = 1.0, 1.0
    space.add(floor)
    nodes = []
    no_self = pymunk.ShapeFilter(group=1)
    for p, mu in zip(body.positions, body.friction):
        b = pymunk.Body(sf.NODE_MASS, pymunk.moment_for_circle(sf.NODE_MASS, 0, NODE_RADIUS))
        b.position = (float(p[0]), float(p[1]) + NODE_RADIUS)
        shape = pymunk.Circle(b, NODE_RADIUS)
        shape.friction, shape.elasticity, shape.filter = float(mu), sf.RESTITUTION, no_self
        space.add(b, shape)
        nodes.append(b)
    springs = []
    for (a, e), rest, k in zip(body.springs, body.rest, body.stiffness):
        s = pymunk.DampedSpring(nodes[a], nodes[e], (0, 0), (0, 0), float(rest), float(k), _damping(k))
        space.add(s)
        springs.append(s)
    def set_rest(m, r):
        springs[m].rest_length = r

    def advance():
        for _ in range(substeps):
            space.step(sf.DT / substeps)

    return _play(genotype, body, rng, nodes, set_rest, advance)


def run_box2d(genotype, substeps: int = 6, seed: int = 0, velocity_iterations: int = 5) -> dict:
    """One 60 s episode in Box2D; returns fitness and the worst rigid strain."""
    from Box2D import b2

    body = sf.build_body(Morphology())
    rng = np.random.default_rng(seed)
    world = b2.world(gravity=(0.0, -sf.GRAVITY), doSleep=False)
    ground = world.CreateStaticBody(position=(0, -1.0))
    ground.CreateFixture(shape=b2.polygonShape(box=(1e4, 1.0)), friction=1.0, restitution=sf.RESTITUTION)
    density = sf.NODE_MASS / (math.pi * NODE_RADIUS ** 2)
    nodes = []
    for p, mu in zip(body.positions, body.friction):
        b = world.CreateDynamicBody(position=(float(p[0]), float(p[1]) + NODE_RADIUS), fixedRotation=True)
        b.CreateFixture(shape=b2.circleShape(radius=NODE_RADIUS), density=density, friction=float(mu),
                        restitution=sf.RESTITUTION, groupIndex=-1)
        nodes.append(b)
    joints = []
    for (a, e), rest, k in zip(body.springs, body.rest, body.stiffness):
        reduced = nodes[a].mass * nodes[e].mass / (nodes[a].mass + nodes[e].mass)
        j = world.CreateDistanceJoint(bodyA=nodes[a], bodyB=nodes[e], anchorA=nodes[a].position,
                                      anchorB=nodes[e].position, collideConnected=False,
                                      frequencyHz=math.sqrt(k / reduced) / (2 * math.pi), dampingRatio=1.0)
        j.length = float(rest)
        joints.append(j)
    def set_rest(m, r):
        joints[m].length = r

    def advance():
        for _ in range(substeps):
            world.Step(sf.DT / substeps, velocity_iterations, 1)

    return _play(genotype, body, rng, nodes, set_rest, advance)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m devoevo_gym.benchmarks.peers",
                                     description="One 60 s starfish episode (a random gait, adult) in pymunk "
                                                 "and in Box2D: fitness, worst rigid strain, CPU time.")
    parser.add_argument("--substeps", type=int, help="substeps per 5 ms step (default: each one's converged "
                                                     "setting, pymunk 3, Box2D 6)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the gait and of the motor noise")
    args = parser.parse_args(argv)
    genotype = np.random.default_rng(args.seed).random((1, sf.N_GENES))
    for name, run, substeps in (("pymunk", run_pymunk, 3), ("Box2D", run_box2d, 6)):
        substeps = args.substeps or substeps
        start = time.process_time()
        try:
            r = run(genotype, substeps=substeps, seed=args.seed)
        except ImportError as exc:
            print(f"{name}: not installed ({exc}); pip install 'devoevo-gym[bench]'")
            continue
        state = f"worst rigid strain {r['max_rigid_strain']:.1%}" if r["finite"] else "blew up (NaN)"
        print(f"{name}, {substeps} substeps: fitness {r['fitness']:+.2f} m, {state}, "
              f"{time.process_time() - start:.1f} s CPU")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
