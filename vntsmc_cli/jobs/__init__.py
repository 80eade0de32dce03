"""The jobs behind the ``vntsmc`` subcommands: what a run does, writes and prints.

A job takes one typed spec (:mod:`~vntsmc_cli.jobs.specs`: every option with its default,
once), runs the libraries' parts (:mod:`vntsmc_jax`, :mod:`tuning`) and writes its files
and figures; the subcommand modules of :mod:`vntsmc_cli` only parse arguments into the
spec, and notebooks or config files may fill it in as well.  Each job module is imported
when its subcommand runs.

* :mod:`~vntsmc_cli.jobs.tune`: ``vntsmc tune`` (:class:`~vntsmc_cli.jobs.specs.TuneSpec`);
* :mod:`~vntsmc_cli.jobs.compare`: ``vntsmc tune-compare``
  (:class:`~vntsmc_cli.jobs.specs.CompareSpec`);
* :mod:`~vntsmc_cli.jobs.study`: ``vntsmc study`` (:class:`~vntsmc_cli.jobs.specs.StudySpec`),
  with its checkpoint (:mod:`~vntsmc_cli.jobs.study_store`) and figures
  (:mod:`~vntsmc_cli.jobs.study_plots`);
* :mod:`~vntsmc_cli.jobs.reproduce`: ``vntsmc reproduce``
  (:class:`~vntsmc_cli.jobs.specs.ReproduceSpec`), its figures
  :mod:`~vntsmc_cli.jobs.reproduce_plots`;
* :mod:`~vntsmc_cli.jobs.bench`: ``vntsmc bench`` (:class:`~vntsmc_cli.jobs.specs.BenchSpec`);
* :mod:`~vntsmc_cli.jobs.report`, :mod:`~vntsmc_cli.jobs.schedule_report`: the tuning
  reports and figures (matplotlib);
* :mod:`~vntsmc_cli.jobs.scenario_defaults`: what the jobs do with each scenario;
* :mod:`~vntsmc_cli.jobs.explore`: the notebooks' helpers.
"""
