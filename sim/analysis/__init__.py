"""The analyses of the seed's Section V–VI on our own objects: convergence (Fig. 2), sensitivity (Figs. 8, 9),
correlation with measured success rates (Fig. 6), the DbU–DcU scatter (Fig. 13) and the early-termination funnel
(Fig. 15). Each writes a JSON summary and a PNG (matplotlib, Agg backend: headless).
"""
