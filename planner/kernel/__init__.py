"""The SCP kernel in pieces, each answering one question.

- `options`: how the subproblem is formed (objective, discretization, hard or soft form, active set).
- `problem`: the problem data of one scenario and one assignment (bounds, pairs, obstacles, targets).
- `nominal`: the iterate, a trajectory of every UAV.
- `layout`: where each variable lives in the solver's vector, and its scaling.
- `clearance`: the margins asked beyond each constraint (chord margins and fine-grid repairs).
- `active_set`: which avoidance half-spaces a step can make active.
- `conic`: the conic program handed to a solver backend.
- `assembly`: the sparse assembly: static rows built once, numbers filled per iteration.
- `evaluation`: the nonlinear model: defects, violations and the penalized merit.
- `trust`: the trust-region rules, interchangeable strategies behind a registry.

`rendezvous.planner.transcription.Transcription` composes them (it owns its program);
`rendezvous.planner.scp` iterates; `rendezvous.planner.solvers` plugs the backends in.
Nothing here keeps state between calls: what a step produces is returned.
"""
