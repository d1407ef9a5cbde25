"""Synthetic trials with known ground truth: test data for the tests and the benchmarks (bench/), never used by
the production code.

* :mod:`.synthetic`     -- messy simulated trial bags (stand, walk, carry segments; the sensor model sampled
  straight into a bag) with every simulated step as ground truth
* :mod:`.rig_synthetic` -- a trial recorded through the emulated rig (simulator -> emulated Q8 -> DAQ engine ->
  bag, in-process on a virtual clock) with the rig's phases, heel strikes and steps as ground truth
* :mod:`.basin_shapes`  -- exact test basins for the BoA edge algorithm (the thesis's test curve, tongues, thin
  bands) and the distances that measure a trace against them

They live in the package rather than under test/ because the benchmarks build the same trials.
"""
