"""Tree search over ``B`` trees in lockstep: the tree storage, the selection rules (PUCT and Gumbel AlphaZero), the
simulators and leaf evaluators, the roll-out leaf mixing, the game driver that plays batches of games with them, and
the settings of the search at inference (:mod:`sb3_r2.search.options`).

The search knows no problem: an env offers the search protocol (:mod:`sb3_r2.common.protocol`), and roll-outs are
objects handed in by the caller that knows the problem (:mod:`sb3_r2.baselines.rollouts` for bin packing). A search is
built complete by :func:`sb3_r2.search.mcts.make_search` (its selection, its roll-outs, its incumbent), and its
:class:`~sb3_r2.search.selection.Selection` also holds its move rule, so no caller tells the searches apart by name.

Where two settings of ``sb3-r2 solve --method r2`` go, file by file (``tests/test_search_route.py`` checks that each
file holds the names given):

``--simulations``

1. ``sb3_r2/experiments/cli.py``: ``--simulations`` -> ``SolveOptions.simulations`` (``options_from_args``).
2. ``sb3_r2/baselines/runner.py``: ``solve_to_file`` resolves the options once (``method_defaults``, whose r2
   defaults are those of :func:`~sb3_r2.search.options.resolve_search_options`), writes them into the header and
   hands them to the method.
3. ``sb3_r2/baselines/search_methods.py``: ``solve_r2_batch`` -> ``search_options(opts)``, an
   :class:`~sb3_r2.search.options.R2SearchOptions` whose ``n_simulations`` it holds -> ``model.solve(options=...)``.
4. ``sb3_r2/r2zero/solving.py``: ``R2Zero.solve`` -> ``play_games(..., n_simulations=...)``.
5. ``sb3_r2/search/game_driver.py``: ``play_games`` runs ``search.search(trees, n_simulations)`` every move
   (``BatchedMCTS.search``, :mod:`sb3_r2.search.mcts`: that many simulation waves).

``--rollout-mix``

1. ``sb3_r2/experiments/cli.py``: ``--rollout-mix`` -> ``SolveOptions.rollout_mix``.
2. ``sb3_r2/baselines/runner.py``: resolved once and recorded, as above.
3. ``sb3_r2/baselines/search_methods.py``: ``search_options(opts).rollout_mix``; above 0 the roll-out object is built
   (``make_rollout``) and both go to ``model.solve(options=..., rollout=...)``.
4. ``sb3_r2/r2zero/solving.py``: ``R2Zero.solve`` checks it and builds the search with it
   (``_make_search(rollout=..., rollout_mix=...)``, :mod:`sb3_r2.r2zero.search_plumbing`).
5. ``sb3_r2/search/mcts.py``: ``make_search`` wraps the network's evaluator with ``mixed_evaluator``
   (:mod:`sb3_r2.search.leaf_mixing`), which mixes ``(1 - rollout_mix) v + rollout_mix z`` at every leaf.
"""
