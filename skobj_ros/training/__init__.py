"""Training, evaluation (mAcc / top-1) and the paper's ablation."""
