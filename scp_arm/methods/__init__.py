"""The methods wing: the acceleration QP (:mod:`.accel_qp`), time-optimal certificates
(:mod:`.time_optimal`), pose problems through IK (:mod:`.poses`), initial guesses
(:mod:`.guesses`) and every variant of the local SCP solve (:mod:`.local_solve`).
"""
