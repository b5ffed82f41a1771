name: lunar_lander
