"""possjax's command lines, plots, benchmarks and the thesis's reproduction; importing it adds its config
groups (conf/) to those `possjax.compose_config` composes."""

from possjax.experiments import conf as _conf  # noqa: F401  (registers the config groups)
