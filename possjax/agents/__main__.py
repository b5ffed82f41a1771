"""`python -m possjax.agents`: regenerate experiments/conf/algo/*.yaml from the algos' config dataclasses."""

from possjax.agents.hyper import write_yaml

for path in write_yaml():
    print(path)
