"""The training and the evaluation composed: what `reinead demo` and `reinead evaluate` run.

The evaluation (`reinead.eval`) judges trained defenders and trains nothing; the training
(`reinead.train`) knows nothing of attacks' tables. This floor joins them: `evaluate` trains
what an evaluation config's defenders need (the Rein-EAD stages, the baselines' models, the
further geometries' phases) and has it judged; `ablation` trains the variants of tables 2 and 4
and judges them together.
"""
