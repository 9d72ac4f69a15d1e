"""Agreement expected between two runs of one scenario on engines that round differently.

The general kernel, the generated fast path and the single-scenario engine compute the
same trajectory with operations in different orders (vectorised, contracted into FMAs,
on a 7-state folded or a 9-state system). Each step's exp(M h) is good to about 1e-14
(measured; ``test_ladder_is_exp_to_rounding_in_every_mode`` bounds it by 5e-13), and such
rounding errors spread like a random walk, about √N · 1e-14 ≈ 1e-12 after N = 6000
steps; even if every step's error added up the trajectories would agree to 6e-11.
``RTOL`` covers that with a margin.

The overshoot, 100 (peak − final) / step [%], is a difference of two values near 1, so
its error is absolute: the same budget, in percent of the step.
"""

RTOL = 1e-9
OVERSHOOT_ATOL = 100 * RTOL
