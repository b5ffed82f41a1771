"""The command line's config groups, added to possjax's own (possjax/conf/): config.yaml (the CLI's Hydra
settings on top of possjax's run defaults) and the thesis's presets, `protocol=paper|thesis_code` with their
settings per algo and env (protocol_algo/, protocol_env/)."""

from __future__ import annotations

from pathlib import Path

from possjax import conf
from possjax.rules import Choice

DIR = Path(__file__).resolve().parent
PROTOCOLS = ("paper", "thesis_code")  # protocol/<name>.yaml

conf.use_app(DIR, {"protocol.name": Choice(PROTOCOLS, "protocol/<name>.yaml of the experiments' config")})
