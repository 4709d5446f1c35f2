"""Learning: training data from the simulator (datagen and its labeller), data sets in the TARGO layout, slim
roots and the trainer. The only part of models/ that drives the simulator."""
