# A quick preset: 60 rounds (a few minutes on 2 cores), evaluation every 20 rounds; the rest as cl=paper.
rounds: 60
eval_every: 20
