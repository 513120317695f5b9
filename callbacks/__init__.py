"""Lightning callbacks: closed-loop rollout evaluation and attention image logging."""
