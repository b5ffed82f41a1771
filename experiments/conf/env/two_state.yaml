name: two_state
