"""Message-passing encoder over the edges of a pose graph (torch-geometric).

Nodes gather messages built from their neighbours and the residual features of the joining edges
(both directions); per-edge embeddings combine the two end nodes and the edge's own features; mean and
max pooling of the edge embeddings of each graph give the state the recurrent policy sees.
"""
from __future__ import annotations

import numpy as np
import torch
from torch import nn
from torch_geometric.nn import MessagePassing
from torch_geometric.utils import scatter


def _mlp(sizes: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for a, b in zip(sizes[:-1], sizes[1:]):
        layers += [nn.Linear(a, b), nn.ReLU()]
    return nn.Sequential(*layers[:-1])


class EdgeResidualConv(MessagePassing):
    """One round: ``h_i <- h_i + MLP([h_i, mean_j MLP([h_j, e_ji])])``."""

    def __init__(self, hidden: int, edge_dim: int):
        super().__init__(aggr="mean")
        self.message_mlp = _mlp([hidden + edge_dim, hidden, hidden])
        self.update_mlp = _mlp([2 * hidden, hidden, hidden])

    def forward(self, h: torch.Tensor, edge_index: torch.Tensor, edge_attr: torch.Tensor) -> torch.Tensor:
        agg = self.propagate(edge_index, h=h, edge_attr=edge_attr)
        return h + self.update_mlp(torch.cat([h, agg], -1))

    def message(self, h_j: torch.Tensor, edge_attr: torch.Tensor) -> torch.Tensor:
        return self.message_mlp(torch.cat([h_j, edge_attr], -1))


class PoseGraphEncoder(nn.Module):
    """GNN over edge residuals; ``state_dim = 2 * hidden``."""

    default_conf = {"node_dim": 2, "edge_dim": 8, "hidden": 32, "layers": 2}

    def __init__(self, conf: dict | None = None):
        super().__init__()
        self.conf = {**self.default_conf, **(conf or {})}
        c = self.conf
        self.node_in = nn.Linear(c["node_dim"], c["hidden"])
        self.edge_in = nn.Linear(c["edge_dim"], c["hidden"])
        self.convs = nn.ModuleList(EdgeResidualConv(c["hidden"], c["hidden"]) for _ in range(c["layers"]))
        self.edge_out = _mlp([3 * c["hidden"], c["hidden"], c["hidden"]])
        self.state_dim = 2 * c["hidden"]

    def forward(self, data: dict) -> dict:
        """data: ``nodes [N x node_dim]``, ``edges [M x edge_dim]``, ``edge_index [2 x M]`` (long, into the
        stacked nodes), ``edge_batch [M]`` (graph of each edge), ``num_graphs`` (int B).

        Returns ``node_embeddings [N x H]``, ``edge_embeddings [M x H]``, ``state [B x 2H]``.
        """
        src, dst = data["edge_index"]
        e = torch.relu(self.edge_in(data["edges"]))
        both = torch.stack([torch.cat([src, dst]), torch.cat([dst, src])])
        e_both = torch.cat([e, e])
        h = torch.relu(self.node_in(data["nodes"]))
        for conv in self.convs:
            h = conv(h, both, e_both)
        edge_emb = self.edge_out(torch.cat([h[src], h[dst], e], -1))
        b = data["num_graphs"]
        pooled_mean = scatter(edge_emb, data["edge_batch"], dim=0, dim_size=b, reduce="mean")
        pooled_max = scatter(edge_emb, data["edge_batch"], dim=0, dim_size=b, reduce="max")
        return {"node_embeddings": h, "edge_embeddings": edge_emb, "state": torch.cat([pooled_mean, pooled_max], -1)}


def batch_observations(nodes: list, edges: list, edge_links: list) -> dict:
    """Stack graph observations (numpy arrays per graph) into one encoder input dict."""
    offsets, total = [], 0
    for n in nodes:
        offsets.append(total)
        total += len(n)
    edge_index = torch.cat([torch.as_tensor(l, dtype=torch.long).T + o for l, o in zip(edge_links, offsets)], 1)
    edge_batch = torch.cat([torch.full((len(e),), k, dtype=torch.long) for k, e in enumerate(edges)])
    return {"nodes": torch.as_tensor(np.concatenate(nodes), dtype=torch.float32),
            "edges": torch.as_tensor(np.concatenate(edges), dtype=torch.float32),
            "edge_index": edge_index, "edge_batch": edge_batch, "num_graphs": len(nodes)}
