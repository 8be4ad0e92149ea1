"""``irpred demo``: the command (:mod:`irpred.demo.cli`) and the built-in scene it scores
(:mod:`irpred.demo.scenes`)."""
