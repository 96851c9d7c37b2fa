"""The invariant-set kernel: verified LP maxima and the Kolmanovsky–Gilbert iteration.

Used by the terminal set of the MPC (:mod:`pamcert.certificate.terminal`) and by the polytope O
of the local bound (:mod:`pamcert.certificate.invariance`); both build their constraint set
and disturbance, then call the same code here:

- :mod:`~pamcert.certificate.sets.lp` — ``max cᵀy`` over a polyhedron inside a known box, with
  an upper bound verified from the dual multipliers (weak duality with the residual bounded on
  the box), so a redundancy decision never rests on a solver's status; the back ends
  (incremental HiGHS through ``highspy``, the default; scipy's ``linprog``; DAQP) are
  injectable;
- :mod:`~pamcert.certificate.sets.kg` — the Kolmanovsky–Gilbert iteration for the maximal
  robust positively invariant subset of a *symmetric* polyhedron, with the empty-set test
  done from the right-hand sides alone before any LP.

Conventions, stated once: a symmetric polyhedron is given by its *pair rows*
``{y : |P_k y| ≤ c_k}``; rows added by the iteration have unit Euclidean norm; every LP is
posed over a set that lies in the box ``|y_i| ≤ box_i``, which the caller guarantees (the box
rows belong to the set).
"""
