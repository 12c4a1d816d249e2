//! (op family under construction)
