"""Visual world model: latent subgoal prediction f_pred^{m+1} from obs_m, a_{m+1}, X_{m+1} and q_m
(docs/architecture.md)."""
