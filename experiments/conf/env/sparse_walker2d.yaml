name: sparse_walker2d
