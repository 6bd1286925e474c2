"""The comparison study: RPO against SHAC, SAPO and PPO, its stability and its ablations, one command per figure.

    python -m benchmarks.study run classic [--seeds 0 1 ...] [--jobs 2] [--dry-run]   # train what is not finished
    python -m benchmarks.study report classic                                           # tables, JSON, plots
    python -m benchmarks.study run stability && python -m benchmarks.study report stability
    python -m benchmarks.study run ablation && python -m benchmarks.study report ablation
    python -m benchmarks.study random classic          # random-policy returns under the evaluation protocol

Figures (:data:`protocol.FIGURES`; a figure is a set of envs, each with its default seeds, and of variants, each an algorithm
with its ``hyperparams/<algo>.yml`` entry and optional ``--set`` overrides):

- ``classic``: RPO, SHAC, SAPO and PPO with their shipped entries on ``WarpPendulum-v0``, ``WarpCartPoleSwingUp-v0`` and
  ``WarpAcrobotSwingUp-v0``, seeds 0-9. The report: final return per env and method (IQM with a 95% stratified-bootstrap
  interval, median, mean), the min-max normalised aggregate over the envs (IQM, median and mean with intervals, the
  performance profile, the IQM curve against env steps), the env steps and the training seconds to each env's
  threshold by two criteria, and the ratios SHAC/RPO, SAPO/RPO and PPO/RPO of the median steps ("RPO needs X times
  fewer env steps than ...") with bootstrap intervals.
- ``stability``: on ``WarpCartPoleSwingUp-v0`` (seeds 0-9) and ``WarpHopper-v0`` (seeds 0-4), the shipped RPO against
  ``shac_reuse`` (SHAC's gradient reused for 5 epochs with neither the KL penalty nor the ratio clip), ``rpo_rms``
  (dR/du divided by its RMS per window) and ``rpo_adaptive_kl`` (PPO's adaptive KL coefficient, target 0.05).
  Besides the above: per update (SB3's ``progress.csv``) ``train/kl``, ``train/rho_max``,
  ``train/effective_sample_fraction`` and ``train/grad_norm_dR_du``, their median and maximum (for the share in clip:
  minimum) over a run's updates and a plot of each against env steps, and whether any run blows up (:data:`KL_LIMIT`,
  :data:`RHO_LIMIT`, a skipped non-finite update or a ``NonFiniteTrainingError``).
- ``ablation``: RPO's parts on ``WarpCartPoleSwingUp-v0`` (seeds 0-9) and ``WarpHopper-v0`` (seeds 0-2): no KL penalty,
  no clip, K = 1, 3, 10 epochs, a narrow clip (0.2 both ways), no entropy bonus, a tuned entropy temperature. The
  report is the classic one, every variant against the shipped RPO; the diagnostics go to the JSON.

Protocol (:data:`protocol.ENVS`): every method of an env gets the same env-step budget, rounded up to a multiple of every
variant's rollout (n_envs x n_steps) so that they all stop at the same step, and the same evaluation cadence (the
divisor of the budget closest to budget / :data:`EVALUATIONS` that is a multiple of :data:`EVAL_GRAIN`, or the env's
fixed ``eval_every``), so the curves of an env share one grid of evaluation steps. Each evaluation is
``locomotion_learning.py``'s: the deterministic policy plays ``eval_episodes`` full episodes from start states fixed
per seed (the same for every method). A run's final return is the mean of its last 3 evaluations.

``run`` starts ``python -m benchmarks.locomotion_learning`` (resumable: a partial run goes on from its checkpoint, a finished
one is skipped) ``--jobs`` at a time with one torch thread each, into
``benchmarks/results/study/<figure>/<variant>/<env>/<algo>_seed<seed>/`` (``curve.json``, ``progress.csv``, the model),
its log beside that folder (``<algo>_seed<seed>.log``), and appends each sitting to ``<figure>/sittings.jsonl``.
``report`` reads every curve of the figure, finished or not (it says how many are not), prints Markdown tables and
writes ``benchmarks/results/study_<figure>.json`` (the machine, the versions, every run's settings and curve, the
criteria, the numbers of every table) and ``study_<figure>_*.png``. For a smoke test, ``--budget-scale 0.02`` shrinks
every budget and cadence; such runs must go to their own ``--results`` folder (and ``report --out`` elsewhere).
Changing a budget in :data:`protocol.ENVS` after runs have started resumes them with their linear schedules stretched over the
new total: start such runs afresh (delete their folders).

The modules: :mod:`~benchmarks.study.protocol` (envs, variants, figures, criteria, the constants of the analysis),
:mod:`~benchmarks.study.files` (where the runs live, the records beside them), :mod:`~benchmarks.study.run` (``run``
and ``random``), :mod:`~benchmarks.study.runs` (a figure's runs as the report reads them),
:mod:`~benchmarks.study.stats` (bootstrap, IQM, crossings), :mod:`~benchmarks.study.tables` (one function per table),
:mod:`~benchmarks.study.report` (``report``: the tables, the JSON), :mod:`~benchmarks.study.plots` (the PNGs) and
``__main__`` (the command line).
"""
