# logger=wandb: the CSV rows also go to one Weights & Biases run per possjax run, files in RUN_DIR/wandb/
# (pip install "possjax[wandb]"; an offline run is uploaded later with `wandb sync RUN_DIR/wandb/offline-run-*`).
name: wandb
project: possjax  # W&B project
entity: null      # W&B user or team (null: your default entity)
group: null       # W&B run group, e.g. a sweep's name (null: none)
mode: null        # online, offline or disabled; null: online when W&B credentials are set (WANDB_API_KEY or `wandb login`), else offline; WANDB_MODE, when set, decides
