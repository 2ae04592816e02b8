"""The maps of the RBM's hidden states, fitted from the data: a classification EM and decoder tuning.

After the RBM is fitted, each of its hidden states should decode to one whole map of the task family.
``tune_decoder_to_states`` finds those maps from the data alone and fits a copy of the VAE's decoder
to them:

1. templates are laid down greedily, most informative samples first (``_greedy_templates``), and
   matched one-to-one to the RBM's states (``_match``);
2. a majority-vote EM over the samples' seen cells, then a *classification* EM over the variable
   cells (``_classification_em``): a sample tied between states splits its vote evenly in the first,
   so a goal blue in one of four variants came out red in all four states; hard assignment on
   per-cell colour frequencies does not collapse the states as soft responsibilities did;
3. the state prior is the posterior mean of a Dirichlet over the states' frequencies, fitted to
   every collected episode's likelihood under the final maps (``mtrlx.models.prior``: each episode
   one draw of the task, partial views counted, the concentration fitted by type-II maximum
   likelihood), not the equal shares of tied samples;
4. the decoder is tuned in rounds of steps until every state map is drawn (or a step cap).

The paper's Algorithm 1 (``alg1``) never sees any of this: it decodes with the untuned VAE.
"""

from __future__ import annotations

import itertools
import time
from typing import Any

import numpy as np
import torch

from mtrlx.data.collect import Dataset
from mtrlx.models.decoder_spread import decoder_steps
from mtrlx.models.prior import fit_state_prior, ml_weights
from mtrlx.models.rbm import GaussianBernoulliRBM
from mtrlx.models.vae import MaskedConvVAE
from mtrlx.worlds.world import BLUE, EMPTY, MARKERS, PALETTE_F, RED, START, rgb_to_cells

#: Palette codes of the cells that tell maps apart in the task family (goals and markers).
GOALS_AND_MARKERS = (RED, BLUE, *MARKERS)


def variable_cells(images: np.ndarray, masks: np.ndarray) -> np.ndarray:
    """``(H, W)`` bool: cells seen in at least two different palette colours across the samples."""
    img = np.asarray(images)
    if img.dtype == np.uint8:
        img = img.astype(np.float32) / 255.0
    cells = rgb_to_cells(img).astype(np.int64)
    cells[cells == START] = EMPTY
    seen = np.asarray(masks) > 0
    n_codes = 9
    present = np.zeros((n_codes, *cells.shape[1:]), dtype=bool)
    for code in range(n_codes):
        present[code] = ((cells == code) & seen).any(0)
    return present.sum(0) >= 2


def informative_mask(images: np.ndarray, masks: np.ndarray) -> np.ndarray:
    """``(N,)`` bool: samples that saw at least one variable cell."""
    var = variable_cells(images, masks)
    return ((np.asarray(masks) > 0) & var).any((1, 2))


def _observed_cells(ds: Dataset, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    cells = rgb_to_cells(ds.images[rows].astype(np.float32) / 255.0).astype(np.int64)
    cells[cells == START] = EMPTY
    return cells, np.asarray(ds.masks[rows]) > 0


def informative_cells(ds: Dataset) -> np.ndarray:
    """``(H, W)`` bool: the data's variable cells (see ``variable_cells``)."""
    return variable_cells(ds.images, ds.masks)


def _greedy_templates(obs: np.ndarray, seen: np.ndarray, var: np.ndarray, n: int) -> np.ndarray:
    """``n`` template maps ``(n, H, W)`` (-1 = unknown) from samples taken most informative first:
    a sample joins the first template it agrees with on every cell both know (filling its unknown
    cells), starts a new template while fewer than ``n`` exist, else joins the least contradicted.
    Most-informative-first means the templates are laid down by the samples that link several
    variable cells (marker and goals together), before partial views can fill them inconsistently."""
    order = np.argsort(-(seen & var).sum((1, 2)), kind="stable")
    temps: list[np.ndarray] = []
    for i in order:
        o, m = obs[i], seen[i]
        bad = [int(((t >= 0) & m & (t != o)).sum()) for t in temps]
        if temps and min(bad) == 0:
            j = bad.index(0)
        elif len(temps) < n:
            temps.append(np.full(o.shape, -1, dtype=np.int64))
            j = len(temps) - 1
        else:
            continue  # contradicts every template: leave it to the EM's majority vote
        t = temps[j]
        fill = m & (t < 0)
        t[fill] = o[fill]
    while len(temps) < n:
        temps.append(np.full(obs.shape[1:], -1, dtype=np.int64))
    return np.stack(temps)


def _match(score: np.ndarray) -> np.ndarray:
    """``state_of[t]``: a one-to-one assignment of templates (rows) to states (columns) with the
    largest total score; exhaustive for up to 8 states, greedy beyond."""
    S = score.shape[0]
    if S <= 8:
        best = max(itertools.permutations(range(S)), key=lambda q: sum(score[t, q[t]] for t in range(S)))
        return np.asarray(best, dtype=np.int64)
    out = np.full(S, -1, dtype=np.int64)
    sc = score.astype(np.float64).copy()
    for _ in range(S):
        t, st = np.unravel_index(np.argmax(sc), sc.shape)
        out[t] = st
        sc[t, :] = -np.inf
        sc[:, st] = -np.inf
    return out


def _classification_em(
    obs: np.ndarray, seen: np.ndarray, maps: np.ndarray, var: np.ndarray, n_codes: int, iters: int,
    *, noise: float = 0.05, alpha: float = 0.5,
) -> tuple[np.ndarray, np.ndarray, int, bool]:
    """Classification EM over the variable cells ``var`` with per-cell colour frequencies, started at
    ``maps``; returns ``(maps, assignments (n, S), iterations, converged)``.

    Why, after the majority-vote EM: a sample tied between states (it saw a goal but no marker)
    splits its vote evenly, so a goal cell seen red in three variants and blue in one comes out red
    in all four states, and the majority vote keeps it so (steps4 with 1000 episodes: the magenta
    state drawn with no blue goal). Here each state keeps the frequency of every colour its samples
    showed in a cell, and a sample goes to the state(s) under which what it saw is most likely: the
    few samples that saw the marker with the goal tip the tied ones, and the states separate. Hard
    assignment, not soft: with soft responsibilities a state with mixed frequencies explains every
    partial view a little, absorbs them, and all states collapse into one (measured)."""
    n, S = len(obs), len(maps)
    cols = np.flatnonzero(var.ravel())
    if n == 0 or cols.size == 0:
        return maps, np.full((n, S), 1.0 / S), 0, True
    o = obs.reshape(n, -1)[:, cols]
    m = seen.reshape(n, -1)[:, cols]
    onehot = np.stack([((o == c) & m).astype(np.float64) for c in range(n_codes)])  # (C, n, K)
    theta = np.full((S, n_codes, cols.size), noise / (n_codes - 1))
    np.put_along_axis(theta, maps.reshape(S, -1)[:, cols][:, None, :], 1.0 - noise, axis=1)
    resp = np.full((n, S), -1.0)
    ok = False
    it = 0
    for it in range(1, iters + 1):  # noqa: B007 (returned)
        ll = np.einsum("cnk,sck->ns", onehot, np.log(theta))
        best = ll >= ll.max(1, keepdims=True) - 1e-9
        new = best / best.sum(1, keepdims=True)
        ok = np.array_equal(new, resp)
        resp = new
        if ok:
            break
        counts = np.einsum("ns,cnk->sck", resp, onehot)
        theta = (counts + alpha) / (counts.sum(1, keepdims=True) + n_codes * alpha)
    out = maps.reshape(S, -1).copy()
    out[:, cols] = theta.argmax(1)
    return out.reshape(maps.shape), resp, it, ok


def _mixing_weights(mism: np.ndarray, *, noise: float = 1e-3, iters: int = 1000, tol: float = 1e-10) -> np.ndarray:
    """``(S,)`` maximum-likelihood state frequencies of the samples, given their mismatch counts
    ``(n, S)`` against fixed state maps (``noise`` per wrong cell, the likelihood posterior's model).

    Why not the share of each sample's best states: a sample that two states explain equally (it saw
    a red goal that both draw) would count half to each whatever the other samples say, and a state
    drawn slightly better everywhere would take all of them; the prior then skews the plans (tri, a
    3-variant world with 4 states: 0.48 / 0.33 / 0.19 for equal variants, 1.29 x bayes's length).
    With the maps fixed the likelihood is concave in the weights, so this EM finds its one optimum."""
    n, S = mism.shape
    if n == 0:
        return np.full(S, 1.0 / S)
    ll = mism * np.log(noise)
    ll = ll - ll.max(1, keepdims=True)
    pi = ml_weights(np.exp(ll), iters, tol)  # (n, S) likelihoods, the best state of each sample at 1
    return (pi + 1e-6) / (1.0 + 1e-6 * S)  # no state at exactly 0: a log prior


def episode_mismatches(ds: Dataset, maps: np.ndarray, chunk: int = 256) -> np.ndarray:
    """``(N, S)`` int: per collected episode (every one, informative or not), the seen cells that
    each state's map ``maps (S, H, W)`` draws in another colour. In chunks of episodes, so the
    decoded seen maps of a large dataset are never all in memory."""
    out = np.zeros((len(ds), len(maps)), dtype=np.int64)
    for lo in range(0, len(ds), chunk):
        rows = np.arange(lo, min(len(ds), lo + chunk))
        obs, seen = _observed_cells(ds, rows)
        for st in range(len(maps)):  # one state at a time: (chunk, H, W), not (chunk, S, H, W)
            out[rows, st] = ((obs != maps[st]) & seen).sum((1, 2))
    return out


def _fill_unseen(maps: np.ndarray, known: np.ndarray, var: np.ndarray, obs: np.ndarray, seen: np.ndarray) -> np.ndarray:
    """Fill each state's cells that none of its samples saw, on the variable cells, the cells ever
    seen in a goal or marker colour and the cells no sample ever saw (``label_blocks`` regions of
    their union): the colour of the nearest cell of the same region that the state's samples saw;
    where they saw none of it, the colour most samples saw there (a never-seen cell keeps the
    decoder's).

    Why: the EM leaves a variable cell no sample of the state saw at a flat frequency's argmax, the
    empty colour, and cells nobody saw stay as the decoder draws them (black): at 56 x 56 a 6 x 6
    goal block on the edge has rows no random walk sees (entering the goal ends the episode), and
    18 goal cells per state were drawn as floor (goal_acc_min 0.87). A block of the family is
    painted as one (a goal is all red or all blue in a variant), so its seen cells are the best
    guess for its unseen ones."""
    from scipy import ndimage

    from mtrlx.worlds.blocks import label_blocks

    out = maps.copy()
    never = ~seen.any(0)
    n_codes = PALETTE_F.shape[0]
    votes = np.stack([((obs == c) & seen).sum(0) for c in range(n_codes)])  # (C, H, W) over all samples
    # Cells ever seen in a goal or marker colour can differ between maps even when the data show
    # them in one colour only (56 x 56, 8 variants: goal cells only one variant's walks saw, red,
    # were drawn red in the state whose goal they are, blue; goal_acc_min 0.93).
    coloured = votes[list(GOALS_AND_MARKERS)].sum(0) > 0
    region = var | never | coloured
    lab = label_blocks(region)
    overall = np.where(region & ~never, votes.argmax(0), maps)  # (S, H, W): the majority colour seen
    for st in range(maps.shape[0]):  # one distance transform per state, not per cell
        have = region & ~never & known[st]
        gap = region & ~have
        if not gap.any() or not have.any():
            continue
        idx = ndimage.distance_transform_edt(~have, return_distances=False, return_indices=True)
        near = maps[st][idx[0], idx[1]]
        same = lab[idx[0], idx[1]] == lab  # the nearest seen cell lies in the cell's own region
        out[st] = np.where(gap, np.where(same, near, overall[st]), maps[st])
    return out


def tune_decoder_to_states(
    vae: MaskedConvVAE, rbm: GaussianBernoulliRBM, ds: Dataset, info: np.ndarray, codes: np.ndarray, *,
    em_iters: int = 20, steps: int = 300, lr: float = 1e-2, max_steps: int = 3000, extra_round: int = 100,
    cem_iters: int = 100, templates: np.ndarray | None = None,
) -> dict[str, Any]:
    """Make the decoded map of every RBM state mean ``b + W h`` (Algorithm 1's MAP latent) a map that
    the informative samples agree with; sets the RBM's state prior; returns a summary.

    Why: with n hidden units the 2^n state means are constrained (2 units: a parallelogram,
    mu00 + mu11 = mu01 + mu10) while the VAE's clusters need not be, so a state mean can fall between
    clusters and decode to a blend (quad: 4 variants, 2 units). Hard EM over the 2^n state maps,
    in cell space: the initial maps are laid down by the most informative samples
    (``_greedy_templates``) and given to the states whose ``p(h | z)`` assignments agree with them
    most; a sample is assigned, in equal parts, to every state whose map disagrees least with its
    seen cells; each state's map becomes the majority colour, per cell, of its samples (cells none
    of them saw keep the decoder's colour); repeat until stable. (Starting from the ``p(h | z)``
    assignments instead was measured: it stalls in mixed maps, 0.81 of quad's distinguishing cells.) Only the decoder is then trained (cross-entropy
    on the logits, which does not saturate) to output those maps at the state means, so sampling
    is still Algorithm 1: h ~ p(h | x), decode b + W h. The encoder, and so every code, is untouched.

    ``templates`` ``(2^n, H, W)`` (-1 = unknown) replaces the greedy start: the maps
    ``state_count.count_states`` fitted when its greedy start was not the best, or when the states
    found are fewer than ``2^n`` (then repeated: a repeated map shares its weight, so the likelihood
    posterior is unchanged by the spare states).
    """
    t0 = time.perf_counter()
    rows = np.flatnonzero(info)
    obs, seen = _observed_cells(ds, rows)  # (n, H, W)
    S = rbm.n_states
    means = torch.from_numpy(rbm.state_means().astype(np.float32))
    with torch.no_grad():
        cur = rgb_to_cells(vae.decode(means).numpy()).astype(np.int64)
    cur[cur == START] = EMPTY
    logp = rbm.state_log_posterior(codes[rows])  # (n, S)
    n_codes = PALETTE_F.shape[0]
    maps = _greedy_templates(obs, seen, informative_cells(ds), S) if templates is None else templates.copy()
    # Give each template to the state whose p(h | z) assignments agree with it most, so that the
    # literal "rbm" posterior (p(h | z)) stays as consistent with the decoded maps as the codes allow.
    hard = logp.argmax(1)
    agree = np.zeros((S, S))
    for t in range(S):
        ok = ((obs == maps[t]) | (maps[t] < 0) | ~seen).all((1, 2)).astype(np.float64)
        agree[t] = np.bincount(hard, weights=ok, minlength=S)
    state_of = _match(agree)
    maps = maps[np.argsort(state_of)]
    maps = np.where(maps < 0, cur, maps)
    flat_obs, flat_seen = obs.reshape(rows.size, -1), seen.reshape(rows.size, -1)
    weight = np.full((rows.size, S), 1.0 / S)
    changed = True
    it = 0
    for it in range(1, em_iters + 1):  # noqa: B007 (reported below)
        if it > 1:
            votes = np.stack([weight.T @ ((flat_obs == c) & flat_seen) for c in range(n_codes)], 1)  # (S, C, HW)
            maps = np.where(votes.sum(1) > 0, votes.argmax(1), cur.reshape(S, -1)).reshape(cur.shape)
        mism = ((obs[:, None] != maps[None]) & seen[:, None]).sum((2, 3))  # (n, S)
        best = mism == mism.min(1, keepdims=True)
        new = best / best.sum(1, keepdims=True)
        changed = not np.array_equal(new, weight)
        weight = new
        if not changed:
            break
    var = informative_cells(ds)
    maps, resp, cem_it, cem_ok = _classification_em(obs, seen, maps, var, n_codes, cem_iters)
    known = np.einsum("ns,nhw->shw", (resp > 0).astype(np.float64), seen.astype(np.float64)) > 0
    maps = _fill_unseen(maps, known, var, obs, seen)
    prior = fit_state_prior(episode_mismatches(ds, maps), maps)
    freq = prior.mean
    target = torch.from_numpy(PALETTE_F[maps].transpose(0, 3, 1, 2).astype(np.float32))  # (S, 3, H, W)
    params = [q for name, q in vae.named_parameters() if name.startswith("dec_")]
    opt = torch.optim.Adam(params, lr=lr)

    def decoded() -> np.ndarray:
        vae.eval()
        with torch.no_grad():
            got = rgb_to_cells(vae.decode(means).numpy()).astype(np.int64)
        got[got == START] = EMPTY
        return got

    def train_steps(n: int) -> torch.Tensor | None:
        return decoder_steps(vae, opt, means, target, n)

    loss = train_steps(steps)
    done = steps
    got = decoded()
    # A weakly trained decoder (few VAE epochs) can need many more steps to draw every target cell:
    # measured on detour with 15 epochs, 36 goal cells were still walls after 300 steps, and every
    # agent reading these maps saw no goal. Go on, in rounds, until the maps are drawn or max_steps.
    while (got != maps).any() and done < max_steps:
        loss = train_steps(extra_round) or loss
        done += extra_round
        got = decoded()
    spread = 0
    if (got != maps).any():
        # State means too close together to be drawn apart by plain steps (mtrlx.models.decoder_spread).
        from mtrlx.models.decoder_spread import spread_stage

        def drawn() -> bool:
            return not (decoded() != maps).any()

        spread = spread_stage(vae, means, target, drawn, lr=lr, max_steps=max_steps, rounds=extra_round)
        got = decoded()
    rbm.log_prior.copy_(torch.from_numpy(np.log(freq)))
    return {"em_iterations": it, "em_converged": not changed, "cem_iterations": cem_it,
            "cem_converged": cem_ok, "state_frequencies": freq.tolist(), "state_prior": prior.summary(),
            "cells_off_target": int((got != maps).sum()), "decoder_steps": done,
            "final_loss": float(loss.detach()) if loss is not None else None,
            "seconds": time.perf_counter() - t0, **({"spread_steps": spread} if spread else {})}



__all__ = ["episode_mismatches", "informative_cells", "informative_mask", "tune_decoder_to_states", "variable_cells"]
