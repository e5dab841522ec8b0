"""Tree search over ``B`` trees in lockstep: the tree storage, the selection rules (PUCT and Gumbel AlphaZero), the
simulators and leaf evaluators, the roll-out leaf mixing and the game driver that plays batches of games with them.

The search knows no problem: an env offers the search protocol (:mod:`sb3_r2.common.protocol`), and roll-outs are
objects handed in by the caller that knows the problem (:mod:`sb3_r2.baselines.rollouts` for bin packing).
"""
