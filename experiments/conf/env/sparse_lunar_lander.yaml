name: sparse_lunar_lander
