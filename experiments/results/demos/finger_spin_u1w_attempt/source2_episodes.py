# Source 2 of the finger attempt (program 1 of the u1w cell's finals): its episode returns
# over fresh keys, 20 episodes a key, as make_demos and reload_check roll them out (CPU).
import datetime, json, subprocess, sys
import jax, numpy as np
from agpo_jax import envs
from agpo_jax.demos import collect, policies
path = "experiments/results/presets/sweep/u1w/finger_spin__ppo_policies.npz"
header = policies.read_header(path)
collector = collect.make_collector(envs.make("finger_spin"), policies.policy_act(header), 20, 1000)
source = policies.load_policy(path, 1)
rows = []
for key in range(100, 104):
    r = collect.split_episodes(*collector((source.params, source.obs_stats),
                                          jax.random.PRNGKey(key))).returns
    rows.append(dict(key=key, mean=float(r.mean()), first_10=float(r[:10].mean()),
                     last_10=float(r[10:].mean()), returns=np.round(r, 1).tolist()))
every = np.concatenate([row["returns"] for row in rows])
out = dict(date=str(datetime.date.today()), device="CPU (x86_64)",
           commit=subprocess.check_output(["git", "rev-parse", "--short", "HEAD"], text=True).strip(),
           command="python " + " ".join(sys.argv), policies=path, program=1, keys=rows,
           episodes=int(every.size), zero_return_episodes=int((every < 1).sum()),
           mean=float(every.mean()), std=float(every.std()),
           reading="20-episode means over four keys span the spread printed in 'keys'; rare "
                   "episodes return 0, so a 10-episode mean is heavier-tailed than its std says.")
json.dump(out, open(sys.argv[1], "w"), indent=1)
print([round(r["mean"], 1) for r in rows], out["zero_return_episodes"], round(out["mean"], 1))
