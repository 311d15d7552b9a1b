"""The problem wing: the arm (kinematics, dynamics: :mod:`.arm`, :mod:`.state_space`), problem
definitions (:mod:`.definition`), presets, constraints, the transcription and the NLP the engine
solves. Knows nothing of solvers beyond the engine's NLP interface.
"""
