"""fishjax: a differentiable JAX simulator of soft robotic fish driven by muscle-like
active strain, coupled to incompressible flow (Hess, Tan & Gao 2020).

Each module holds one concept; the layer order is in docs/architecture.md:

- :mod:`fishjax.grid`: the periodic half-staggered grid;
- :mod:`fishjax.fluid`: incompressible flow in a moving frame, FFT projection;
- :mod:`fishjax.diagnostics`: vorticity, energy, momentum, CFL;
- :mod:`fishjax.beam`, :mod:`fishjax.material`, :mod:`fishjax.actuation`,
  :mod:`fishjax.solid`: the active-strain neo-Hookean body;
- :mod:`fishjax.kernels`, :mod:`fishjax.coupling`: the fictitious-domain / active-strain
  step, with its solid sub-problem in :mod:`fishjax.solid_update` (the block-tridiagonal
  solves in :mod:`fishjax.blocktri`); :mod:`fishjax.rigid`: bodies with prescribed motion;
- :mod:`fishjax.scene`: a swimming scene from its user-level parameters;
  :mod:`fishjax.swim`: a run of it to HDF5; :mod:`fishjax.analysis`,
  :mod:`fishjax.plots`, :mod:`fishjax.gait`: its figures, pictures, midline fit and
  turning; :mod:`fishjax.controller`: PID control;
- :mod:`fishjax.population`, :mod:`fishjax.tracking`, :mod:`fishjax.evaluation`,
  :mod:`fishjax.optimize`, :mod:`fishjax.workers`, :mod:`fishjax.report`: batched
  closed-loop rollouts of PID genomes, the tracking task and its presets, population
  evaluation, U-NSGA-III with a resumable log, one worker process per CPU core, the
  seed's figures from a run;
- :mod:`fishjax.runner`: chunked scans with blow-up detection;
- :mod:`fishjax.validation`: exact-solution and invariant checks.
"""

from .io import VERSION as __version__

from .grid import Grid as Grid
from .fluid import (FlowConfig as FlowConfig, FlowParams as FlowParams, FlowState as FlowState,
                    Fringe as Fringe, init_flow_state as init_flow_state,
                    make_flow_step as make_flow_step, project as project)
from .runner import (Status as Status, rollout as rollout, describe as describe,
                      jit_rollout as jit_rollout)
from .beam import BeamGeometry as BeamGeometry, make_beam_mesh as make_beam_mesh
from .material import Material as Material
from .coupling import (SwimmerConfig as SwimmerConfig, SwimParams as SwimParams,
                       SwimState as SwimState, init_swim_state as init_swim_state,
                       make_swim_step as make_swim_step, observe as observe,
                       swim_check as swim_check)
from .solid_update import (Explicit as Explicit, Implicit as Implicit,
                           ImplicitCG as ImplicitCG)
from .scene import SwimSetup as SwimSetup
from .swim import run_swim as run_swim
from . import gait as gait
