"""Every place where engage had to interpret the paper, or chose to differ from it.

The report's "Deviations from the paper" section is generated from :data:`DEVIATIONS`; add an
entry here whenever a new interpretation is made, never in a notebook.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["DEVIATIONS", "Deviation"]


@dataclass(frozen=True)
class Deviation:
    """One interpretation or difference.

    Args:
        topic: Short name.
        paper: What the paper says (or leaves open).
        engage: What engage does.
        why: The reason.
    """

    topic: str
    paper: str
    engage: str
    why: str


DEVIATIONS: tuple[Deviation, ...] = (
    Deviation(
        "Ground-truth surfaces",
        "Fig. 3 shows the three success models only as a picture; peak 90% in every position.",
        "One Gaussian bump per position (entrance: 2 h, 1.0 m; food court: 6 h, 2.5 m; cinema: "
        "10 h, 4.0 m), peak 0.9, widths 1.16 h and 1.48 m (engage/world/scenarios/paper.toml).",
        "The widths are calibrated so that the exact expectations match the paper's two anchors, "
        "random ~13% and optimal ~61% (Fig. 4); each position is best at some time of day with "
        "a different best distance, as Fig. 6 and 7 require.",
    ),
    Deviation(
        "Unit of the arrival rates",
        "Table I: minimum rate 1/30, maximal rate 1/10, no unit; Fig. 9: ~80 approaches a day.",
        "Rates are arrivals per 30 s simulation step (4 to 12 people an hour), piecewise linear "
        "with a late-morning and an evening peak; 81.5 expected arrivals a day.",
        "Per minute, even the maximal rate allows only 72 arrivals in 12 h, fewer than Fig. 9's "
        "~80; per 30-s step the 1:3 range of Table I and ~80 a day agree. Read per minute "
        "(~41 a day), the time constant in days doubles and its value in approaches does not "
        "move (notebook 09).",
    ),
    Deviation(
        "Simulation step and position decisions",
        "Algorithm 1 steps time by Delta t (value not given) and chooses a position every step.",
        "Delta t = 30 s; a position decision every step (configurable); arrivals are handled at "
        "the step in which they occur. Only the last decision before each arrival is evaluated.",
        "Decisions between two arrivals are never observed and leave the model unchanged, so "
        "skipping them gives the same trial log at a fraction of the cost.",
    ),
    Deviation(
        "Noise term of the kernel (Eq. 4)",
        "Eq. 4 writes k = sigma_f^2 exp(...) + sigma_n^2 delta_ij for each component, and Eq. 2 "
        "sums two components with alpha_1 = alpha_2 = 1; Table I: sigma_f^2 = 0.5, sigma_n^2 = 1.",
        "The paper preset reads Eq. 4 literally: each of K_t and K_d carries its own noise term, "
        "so K = 0.5 k_t + 0.5 k_d + 2 I (total noise variance 2 sigma_n^2 = 2), zero prior mean.",
        "It is the reading of the equations as printed; the alternative (one noise term, 1) is "
        "the label paper-mixed:noise_variance=1, and notebook 09 measures both: the learning "
        "curve and tau barely move.",
    ),
    Deviation(
        "Lengthscale units",
        "Table I: l = 1 for both kernels, without a unit.",
        "l = 1 h for time of day and l = 1 m for distance.",
        "Time is in hours on [0, 12] and distance in metres on [0, 5] throughout the paper.",
    ),
    Deviation(
        "Fitted hyperparameters (extension)",
        "Fixed hyperparameters (Table I); Sec. V suggests 'an optimization process on every "
        "learning iteration' as future work.",
        "A 'fitted' preset maximises the marginal likelihood (lengthscales, outputscales, noise, "
        "constant mean) inside bounds (lengthscales 1-4 h and m, noise 0.01-1), refitted at the "
        "end of each simulated day, warm-started.",
        "Table I's noise of 2 on 0/1 outcomes makes learning slow; fitting is the paper's own "
        "suggestion. The paper preset stays available and is what reproduces the paper. The box "
        "holds every fit after day 30 (measured: 1-1.9 h, 1-2.4 m) and keeps the reduced-rank "
        "basis small (M = 91) so a 300 x 60 study refits daily in minutes.",
    ),
    Deviation(
        "Distance draws outside D (Eq. 12)",
        "d ~ N(d_mean, sigma_d^2) or N(d_std, sigma_d^2); the paper does not say what happens to a "
        "draw outside D = [0, 5] m.",
        "The Normal is truncated to D (drawn exactly by the inverse CDF), so every logged "
        "distance has an exact density: the three-branch mixture of Eq. 12.",
        "Clipping would put probability atoms at 0 and 5 m; rejection would change nothing but "
        "cost. The density is needed for off-policy evaluation.",
    ),
    Deviation(
        "Test distances x* (Eqs 7-11)",
        "'we select some test values (x*)'; their number is not given.",
        "51 evenly spaced distances over D (every 10 cm); ties go to the first position and "
        "the shortest distance.",
        "Finer than the Normal jitter (sd 0.5 m) of Eq. 12, so the grid does not limit the policy.",
    ),
    Deviation(
        "Learning time constant (result)",
        "'If we fit an exponential to the learning curve ... a learning time constant of 7 days' "
        "(~560 approaches); the fit's form and days are not given.",
        "r(d) = r_inf - (r_inf - r_1) exp(-(d - 1)/tau) fitted to the mean of the replicates over "
        "all days, with a replicate bootstrap; notebook 09 varies every open reading (noise of "
        "Eq. 4, rate unit, Delta t, position interval, surface widths, fit form) and records the "
        "verdict in the paper-vs-engage table.",
        "Not reproduced under any reading that keeps the paper's other anchors: only reading "
        "Table I's rates per minute comes near 7 days, and it does so by halving the approaches a "
        "day (Fig. 9: ~80), leaving tau in approaches where it was, about half of ~560. The "
        "paper's anchors are consistent with one another only for a curve still several points "
        "below its ceiling at day 20 (tau of 7.4-8 days for 18% to 52%); engage's curve meets "
        "the anchors on days 1, 20 and 30 but rises faster in the first week, which sets the "
        "fitted tau and which the paper shows only as a picture (Fig. 8).",
    ),
    Deviation(
        "Success rate of a policy",
        "Success rate = |T_s| / |T| (Problem 1).",
        "Expected rates are arrival-weighted averages of p over T x D, computed by quadrature.",
        "Each approach counts once, which is what a day's |T_s|/|T| estimates.",
    ),
)
