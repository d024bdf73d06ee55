import torch, sys
for at in sys.argv[1:]:
    o = torch.load(f"off_{at}.pt"); u = torch.load(f"ours_{at}.pt")
    p = o["policy"]; a = u["actor"]
    pairs = [("hidden0", p["hidden_layers.0.weight"], a["trunk.0.weight"]), ("hidden1", p["hidden_layers.1.weight"], a["trunk.2.weight"]),
             ("head", torch.cat([p["last_fc_layer.weight"], p["last_fc_log_std.weight"]]), a["head.weight"])]
    for e in (0, 9):
        q = o["q"][e]
        pairs.append((f"q{e}.l0", q["hidden_layers.0.weight"], u["critic"]["linears.0.weight"][e].T))
        pairs.append((f"q{e}.last", q["last_fc_layer.weight"], u["critic"]["linears.2.weight"][e].T))
    print(at, "log_alpha", float(o["log_alpha"]), float(u["log_alpha"]))
    for n, x, y in pairs:
        print(at, n, f"max|diff| {float((x - y).abs().max()):.3g}  max|x| {float(x.abs().max()):.3g}")
