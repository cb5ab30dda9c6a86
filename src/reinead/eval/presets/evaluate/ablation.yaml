# Tables 2 and 4 of the paper: the variants of `reinead.pipeline.ablation`, each trained once on the
# demo's run, against four of the quick attacks.

kind: ablation
attacks: [mim, eot, genap, usp]   # a list picks these of the default attacks, at their budgets
