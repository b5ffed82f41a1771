# logger=tensorboard: the CSV rows also as TensorBoard event files in RUN_DIR/tensorboard/ (one TensorBoard run per seed);
# view with `tensorboard --logdir RUN_DIR` (or a folder of runs; pip install "possjax[tensorboard]").
name: tensorboard
