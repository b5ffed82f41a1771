"""`python -m possjax.agents`: regenerate possjax/conf/algo/*.yaml from the algos' config dataclasses."""

from possjax import conf
from possjax.agents import write_yaml

for path in write_yaml(conf.DIR / "algo"):
    print(path)
