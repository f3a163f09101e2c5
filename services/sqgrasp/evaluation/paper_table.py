"""The paper's Table I (SuperQ-GRASP vs Contact-GraspNet on 20 objects), transcribed.

Each entry is (mRD [deg], mTD [m], mNum) over 8 viewpoints and 50 grasps per view. The
paper's objects are PartNet-Mobility models and five real scans, all NeRF-reconstructed;
ours are procedural stand-ins in the same categories, so a row here and the row of the same
slot in our run are *different objects*. The paper's mRD is the reference code's figure (the
mean over the Euler components of the absolute *mean signed* angle, see ``metrics``), and
its baselines are Contact-GraspNet (``CG+Mesh``, ``CG+Depth``), not our geometric sampler.
"""

from __future__ import annotations

from dataclasses import dataclass

#: Our method names -> the paper's column for the same role.
PAPER_METHOD: dict[str, str] = {
    "SuperQ-GRASP": "SuperQ-GRASP",
    "Sampler+Mesh": "CG+Mesh",
    "Sampler+Depth": "CG+Depth",
}


@dataclass(frozen=True)
class PaperRow:
    """One object of Table I; ``slot`` is our dataset object in the same category position."""

    object: str
    slot: str | None
    figures: dict[str, tuple[float, float, float]]  # paper method -> (mRD, mTD, mNum)


TABLE_I: tuple[PaperRow, ...] = (
    PaperRow(
        "Chair 1",
        "chair_1",
        {
            "SuperQ-GRASP": (6.41, 1.28, 14.25),
            "CG+Mesh": (16.88, 1.78, 23.25),
            "CG+Depth": (21.54, 1.66, 9.13),
        },
    ),
    PaperRow(
        "Chair 2",
        "chair_2",
        {
            "SuperQ-GRASP": (21.19, 1.37, 16.75),
            "CG+Mesh": (18.49, 1.69, 10.13),
            "CG+Depth": (16.81, 1.59, 3.75),
        },
    ),
    PaperRow(
        "Chair 3",
        "chair_3",
        {
            "SuperQ-GRASP": (4.05, 1.30, 15.75),
            "CG+Mesh": (13.67, 1.61, 7.00),
            "CG+Depth": (24.39, 1.69, 8.00),
        },
    ),
    PaperRow(
        "Cart 1",
        "cart_1",
        {
            "SuperQ-GRASP": (22.45, 1.17, 14.38),
            "CG+Mesh": (23.97, 1.44, 29.75),
            "CG+Depth": (17.87, 1.32, 33.38),
        },
    ),
    PaperRow(
        "Cart 2",
        "cart_2",
        {
            "SuperQ-GRASP": (24.86, 1.53, 9.63),
            "CG+Mesh": (17.23, 2.05, 24.50),
            "CG+Depth": (12.89, 1.57, 18.38),
        },
    ),
    PaperRow(
        "Cart 3",
        "cart_3",
        {
            "SuperQ-GRASP": (11.94, 1.26, 14.13),
            "CG+Mesh": (8.20, 1.50, 25.50),
            "CG+Depth": (12.46, 1.46, 29.88),
        },
    ),
    PaperRow(
        "Bucket 1",
        "bucket_1",
        {
            "SuperQ-GRASP": (15.45, 1.23, 4.00),
            "CG+Mesh": (17.05, 1.10, 2.25),
            "CG+Depth": (14.35, 1.28, 5.50),
        },
    ),
    PaperRow(
        "Bucket 2",
        "bucket_2",
        {
            "SuperQ-GRASP": (19.15, 1.27, 9.13),
            "CG+Mesh": (16.85, 1.37, 10.88),
            "CG+Depth": (23.68, 1.47, 14.88),
        },
    ),
    PaperRow(
        "Box 1",
        "box_1",
        {
            "SuperQ-GRASP": (18.32, 1.05, 18.13),
            "CG+Mesh": (37.72, 1.97, 0.88),
            "CG+Depth": (12.89, 1.67, 0.50),
        },
    ),
    PaperRow(
        "Box 2",
        "box_2",
        {
            "SuperQ-GRASP": (4.86, 1.02, 20.88),
            "CG+Mesh": (14.79, 1.22, 12.25),
            "CG+Depth": (28.44, 1.28, 10.88),
        },
    ),
    PaperRow(
        "Suitcase 1",
        "suitcase_1",
        {
            "SuperQ-GRASP": (6.93, 1.43, 12.13),
            "CG+Mesh": (21.74, 1.82, 4.63),
            "CG+Depth": (21.30, 1.45, 2.38),
        },
    ),
    PaperRow(
        "Suitcase 2",
        "suitcase_2",
        {
            "SuperQ-GRASP": (18.11, 1.43, 22.63),
            "CG+Mesh": (23.17, 1.39, 1.88),
            "CG+Depth": (9.05, 1.62, 10.25),
        },
    ),
    PaperRow(
        "Table 1",
        "table_1",
        {
            "SuperQ-GRASP": (14.12, 1.23, 6.88),
            "CG+Mesh": (11.40, 1.26, 24.63),
            "CG+Depth": (17.85, 1.41, 19.25),
        },
    ),
    PaperRow(
        "Table 2",
        "table_2",
        {
            "SuperQ-GRASP": (24.33, 1.29, 17.50),
            "CG+Mesh": (20.35, 1.97, 12.63),
            "CG+Depth": (39.45, 1.55, 1.88),
        },
    ),
    PaperRow(
        "Folding Chair",
        "folding_chair_1",
        {
            "SuperQ-GRASP": (4.77, 1.38, 16.13),
            "CG+Mesh": (20.59, 1.69, 14.13),
            "CG+Depth": (25.41, 1.54, 11.75),
        },
    ),
    PaperRow(
        "Chair 1 (real-world)",
        None,
        {
            "SuperQ-GRASP": (3.66, 1.31, 21.63),
            "CG+Mesh": (17.24, 1.64, 35.25),
            "CG+Depth": (26.41, 1.48, 14.00),
        },
    ),
    PaperRow(
        "Chair 2 (real-world)",
        None,
        {
            "SuperQ-GRASP": (4.68, 1.56, 20.25),
            "CG+Mesh": (6.75, 1.76, 3.50),
            "CG+Depth": (17.23, 1.58, 7.00),
        },
    ),
    PaperRow(
        "Luggage Case (real-world)",
        None,
        {
            "SuperQ-GRASP": (11.57, 1.49, 35.25),
            "CG+Mesh": (27.62, 1.59, 21.00),
            "CG+Depth": (13.66, 1.53, 17.50),
        },
    ),
    PaperRow(
        "Vacuum Cleaner (real-world)",
        None,
        {
            "SuperQ-GRASP": (7.62, 1.60, 41.88),
            "CG+Mesh": (9.40, 1.82, 3.88),
            "CG+Depth": (35.03, 1.75, 1.75),
        },
    ),
    PaperRow(
        "Table (real-world)",
        None,
        {
            "SuperQ-GRASP": (11.43, 1.54, 18.13),
            "CG+Mesh": (27.98, 1.81, 23.28),
            "CG+Depth": (27.52, 1.63, 6.00),
        },
    ),
)
