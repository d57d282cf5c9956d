"""Learning: a compiled module and data in, learned parameters and readable `.fz` rules out.

fit trains membership functions and consequents (losses: the regularisers that keep sets ordered
and readable); checkpoint saves and resumes a fit; export turns learned parameters back into
rules; diff, similarity, shapes and simplify say what moved and what merged; plot_compare draws
before and after. Imports the language and the compiler.
"""
