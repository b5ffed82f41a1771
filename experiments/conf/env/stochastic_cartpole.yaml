name: stochastic_cartpole
