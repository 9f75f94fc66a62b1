//! The only module that sees Embree (`RTC*`) types. (Being written: see the foundation issue.)
