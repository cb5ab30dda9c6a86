# quick's budgets on every held-out scene (180 of the demo world).

test_limit: null
