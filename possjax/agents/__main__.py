"""`python -m possjax.agents`: regenerate experiments/conf/algo/*.yaml from the algos' config dataclasses."""

from possjax.agents import write_yaml
from possjax.config import CONFIG_DIR

for path in write_yaml(CONFIG_DIR / "algo"):
    print(path)
