name: sparse_hopper
